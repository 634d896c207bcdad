#include "core/zernike.h"

#include <cmath>
#include <fstream>
#include <numbers>
#include <sstream>
#include <vector>

#include "core/error.h"

namespace lgtsim {

namespace {
constexpr int kMaxOrder = 10;

double Factorial(int k) { return std::tgamma(k + 1.0); }

// Monomial coefficients (index = power of rho) of N_n^m R_n^|m|(rho).
std::vector<double> RadialMonomials(int n, int m) {
  const int am = std::abs(m);
  std::vector<double> a(n + 1, 0.0);
  const double norm = std::sqrt((m == 0 ? 1.0 : 2.0) * (n + 1));
  for (int s = 0; s <= (n - am) / 2; ++s)
    a[n - 2 * s] = norm * ((s % 2) ? -1.0 : 1.0) * Factorial(n - s) /
                   (Factorial(s) * Factorial((n + am) / 2 - s) * Factorial((n - am) / 2 - s));
  return a;
}
}  // namespace

int OsaIndex(int n, int m) {
  Require(n >= 0 && std::abs(m) <= n && (n - std::abs(m)) % 2 == 0, "no Zernike term of order n, frequency m");
  return (n * (n + 2) + m) / 2;
}

std::pair<int, int> OsaOrders(int j) {
  Require(j >= 0, "Zernike index must be >= 0");
  const int n = static_cast<int>(std::ceil((-3 + std::sqrt(9.0 + 8 * j)) / 2));
  return {n, 2 * j - n * (n + 2)};
}

ZernikeWavefront ReadZernikeFile(const std::string& path) {
  std::ifstream in(path);
  Require(in.good(), "cannot read Zernike file '" + path + "'");
  ZernikeWavefront w;
  std::string line;
  int line_no = 0;
  bool have_pupil = false;
  while (std::getline(in, line)) {
    ++line_no;
    if (const size_t hash = line.find('#'); hash != std::string::npos) line.resize(hash);
    std::istringstream s(line);
    std::string key;
    if (!(s >> key)) continue;
    const std::string where = "'" + path + "' line " + std::to_string(line_no);
    double value = 0;
    std::string rest;
    Require(static_cast<bool>(s >> value) && !(s >> rest) && std::isfinite(value),
            "Zernike file " + where + ": expected \"pupil_mm D\" or \"j c_um\"");
    if (key == "pupil_mm") {
      Require(!have_pupil && value > 0 && value <= 12, "Zernike file " + where + ": one pupil_mm in (0, 12] mm");
      w.pupil_mm = value;
      have_pupil = true;
      continue;
    }
    size_t used = 0;
    int j = -1;
    try {
      j = std::stoi(key, &used);
    } catch (const std::exception&) {
    }
    Require(used == key.size() && j >= 0 && j <= OsaIndex(kMaxOrder, kMaxOrder),
            "Zernike file " + where + ": the OSA index must be a whole number in 0..65");
    Require(!w.coefficients_um.count(j), "Zernike file " + where + ": index " + key + " given twice");
    w.coefficients_um[j] = value;
  }
  Require(have_pupil, "Zernike file '" + path + "' does not state pupil_mm");
  return w;
}

ZernikeWavefront RescaleZernike(const ZernikeWavefront& w, double pupil_mm) {
  Require(std::isfinite(pupil_mm) && pupil_mm > 0 && pupil_mm <= w.pupil_mm + 1e-12,
          "Zernike coefficients can be rescaled to a pupil no larger than the one they were measured over");
  const double eps = pupil_mm / w.pupil_mm;
  ZernikeWavefront out;
  out.pupil_mm = pupil_mm;
  for (int m = -kMaxOrder; m <= kMaxOrder; ++m) {
    std::vector<double> mono(kMaxOrder + 1, 0.0);
    bool any = false;
    for (int n = std::abs(m); n <= kMaxOrder; n += 2) {
      const auto it = w.coefficients_um.find(OsaIndex(n, m));
      if (it == w.coefficients_um.end()) continue;
      any = true;
      const std::vector<double> a = RadialMonomials(n, m);
      for (int k = 0; k <= n; ++k) mono[k] += it->second * a[k];
    }
    if (!any) continue;
    for (int k = 0; k <= kMaxOrder; ++k) mono[k] *= std::pow(eps, k);
    for (int n = kMaxOrder - (kMaxOrder - std::abs(m)) % 2; n >= std::abs(m); n -= 2) {
      const std::vector<double> a = RadialMonomials(n, m);
      const double c = mono[n] / a[n];
      for (int k = 0; k <= n; ++k) mono[k] -= c * a[k];
      if (c != 0 || w.coefficients_um.count(OsaIndex(n, m))) out.coefficients_um[OsaIndex(n, m)] = c;
    }
  }
  return out;
}

ZernikeWavefront ToWearersView(const ZernikeWavefront& w) {
  ZernikeWavefront out = w;
  for (auto& [j, c] : out.coefficients_um) {
    const int m = OsaOrders(j).second;
    const double parity = (std::abs(m) % 2) ? -1.0 : 1.0;
    c *= m >= 0 ? parity : -parity;
  }
  return out;
}

SphereCylinder PrescriptionFromZernike(const ZernikeWavefront& w) {
  Require(w.pupil_mm > 0, "Zernike coefficients need the pupil they were measured over");
  auto c = [&](int n, int m) {
    const auto it = w.coefficients_um.find(OsaIndex(n, m));
    return it == w.coefficients_um.end() ? 0.0 : it->second;
  };
  const double r2 = std::pow(w.pupil_mm / 2, 2);
  const double M = -4 * std::sqrt(3.0) * c(2, 0) / r2;
  const double J0 = -2 * std::sqrt(6.0) * c(2, 2) / r2, J45 = -2 * std::sqrt(6.0) * c(2, -2) / r2;
  SphereCylinder rx;
  rx.cylinder_D = -2 * std::hypot(J0, J45) + 0.0;  // + 0.0: no negative zero
  rx.sphere_D = M - rx.cylinder_D / 2;
  double axis = std::atan2(J45, J0) / 2 * 180 / std::numbers::pi;
  rx.axis_deg = rx.cylinder_D == 0 ? 0 : std::fmod(axis + 180.0, 180.0);
  return rx;
}

ZernikeWavefront ZernikeFromPrescription(const SphereCylinder& rx, double pupil_mm) {
  Require(std::isfinite(pupil_mm) && pupil_mm > 0, "pupil must be > 0 mm");
  const double r2 = std::pow(pupil_mm / 2, 2);
  const double M = rx.sphere_D + rx.cylinder_D / 2;
  const double a = 2 * rx.axis_deg * std::numbers::pi / 180;
  const double J0 = -rx.cylinder_D / 2 * std::cos(a), J45 = -rx.cylinder_D / 2 * std::sin(a);
  ZernikeWavefront w;
  w.pupil_mm = pupil_mm;
  w.coefficients_um[OsaIndex(2, 0)] = -M * r2 / (4 * std::sqrt(3.0));
  w.coefficients_um[OsaIndex(2, 2)] = -J0 * r2 / (2 * std::sqrt(6.0));
  w.coefficients_um[OsaIndex(2, -2)] = -J45 * r2 / (2 * std::sqrt(6.0));
  return w;
}

double HigherOrderRms(const ZernikeWavefront& w) {
  double s = 0;
  for (const auto& [j, c] : w.coefficients_um)
    if (OsaOrders(j).first >= 3) s += c * c;
  return std::sqrt(s);
}

}  // namespace lgtsim
