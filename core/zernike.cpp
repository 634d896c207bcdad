#include "core/zernike.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <memory>
#include <numbers>
#include <sstream>
#include <vector>

#include "core/error.h"
#include "core/text_io.h"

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
  Require(n >= 0 && std::abs(m) <= n && (n - std::abs(m)) % 2 == 0,
          "no Zernike term of order n, frequency m");
  return (n * (n + 2) + m) / 2;
}

std::pair<int, int> OsaOrders(int j) {
  Require(j >= 0, "Zernike index must be >= 0");
  const int n = static_cast<int>(std::ceil((-3 + std::sqrt(9.0 + 8 * j)) / 2));
  return {n, 2 * j - n * (n + 2)};
}

ZernikeWavefront ReadZernikeFile(const std::string& path) {
  // A coefficient list: a few hundred bytes; 1 MiB bounds a wrong file.
  std::istringstream in(ReadTextFile(path, size_t{1} << 20));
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
      Require(!have_pupil && value > 0 && value <= 12,
              "Zernike file " + where + ": one pupil_mm in (0, 12] mm");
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

double ZernikeValue(int j, double rho, double theta) {
  const auto [n, m] = OsaOrders(j);
  const std::vector<double> a = RadialMonomials(n, m);
  double r = 0;
  for (int k = n; k >= 0; --k) r = r * rho + a[k];
  return r * (m >= 0 ? std::cos(m * theta) : std::sin(-m * theta));
}

namespace {
constexpr int kSide = kMaxOrder + 1;  // monomial exponents 0..10 in u and in v

double Binomial(int n, int k) { return Factorial(n) / (Factorial(k) * Factorial(n - k)); }

// Adds c * N R_n^|m|(rho) {cos m theta | sin |m| theta} as monomials u^p v^q:
// rho^k {cos|sin}(M theta) = (u^2 + v^2)^((k - M) / 2) {Re|Im} (u + i v)^M.
void AddTermMonomials(int n, int m, double c, std::vector<double>& out) {
  const int M = std::abs(m);
  const std::vector<double> radial = RadialMonomials(n, m);
  for (int k = M; k <= n; k += 2) {
    if (radial[k] == 0) continue;
    const int t = (k - M) / 2;
    for (int l = (m >= 0 ? 0 : 1); l <= M; l += 2) {      // Re: even powers of i v, Im: odd
      const double i_power = ((l / 2) % 2) ? -1.0 : 1.0;  // i^l = +-1 (Re) or +-i (Im)
      const double angular = Binomial(M, l) * i_power;
      for (int s = 0; s <= t; ++s) {
        const int p = M - l + 2 * s, q = l + 2 * (t - s);
        out[p * kSide + q] += c * radial[k] * angular * Binomial(t, s);
      }
    }
  }
}
}  // namespace

HigherOrderWavefront::HigherOrderWavefront(const ZernikeWavefront& w) {
  Require(std::isfinite(w.pupil_mm) && w.pupil_mm > 0,
          "higher-order aberrations need the pupil they are stated over");
  w_.pupil_mm = w.pupil_mm;
  radius_m_ = w.pupil_mm * 1e-3 / 2;
  monomials_m_.assign(kSide * kSide, 0.0);
  for (const auto& [j, c] : w.coefficients_um) {
    const auto [n, m] = OsaOrders(j);
    Require(std::isfinite(c), "Zernike coefficients must be finite");
    if (n == 0 || n == 2 || c == 0) continue;  // piston moves nothing; the second order is the refraction
    Require(n <= kMaxOrder, "Zernike terms above order 10 are not supported");
    w_.coefficients_um[j] = c;
    AddTermMonomials(n, m, c * 1e-6, monomials_m_);
  }
  constexpr int kRadii = 96, kAngles = 256;
  for (int i = 0; i <= kRadii; ++i)
    for (int a = 0; a < kAngles; ++a) {
      const double r = radius_m_ * i / kRadii, t = 2 * std::numbers::pi * a / kAngles;
      const auto g = Gradient(r * std::cos(t), r * std::sin(t));
      max_slope_ = std::max(max_slope_, std::hypot(g[0], g[1]));
    }
  max_slope_ *= 1.02;
}

double HigherOrderWavefront::WavefrontM(double x, double y) const {
  const double u = x / radius_m_, v = y / radius_m_;
  double sum = 0;
  for (int p = kMaxOrder; p >= 0; --p) {
    double row = 0;
    for (int q = kMaxOrder - p; q >= 0; --q) row = row * v + monomials_m_[p * kSide + q];
    sum = sum * u + row;
  }
  return sum;
}

std::array<double, 2> HigherOrderWavefront::Gradient(double x, double y) const {
  const double u = x / radius_m_, v = y / radius_m_;
  double gx = 0, gy = 0;
  // d/du: sum p a_pq u^(p-1) v^q; d/dv: sum q a_pq u^p v^(q-1), both by Horner.
  for (int p = kMaxOrder; p >= 0; --p) {
    double row_x = 0, row_y = 0;
    for (int q = kMaxOrder - p; q >= 0; --q) {
      const double a = monomials_m_[p * kSide + q];
      row_x = row_x * v + p * a;
      if (q >= 1) row_y = row_y * v + q * a;
    }
    if (p >= 1) gx = gx * u + row_x;
    gy = gy * u + row_y;
  }
  return {gx / radius_m_, gy / radius_m_};
}

std::shared_ptr<const HigherOrderWavefront> EyeHigherOrders(const ZernikeWavefront& osa, double pupil_mm) {
  const ZernikeWavefront w = ToWearersView(pupil_mm < osa.pupil_mm ? RescaleZernike(osa, pupil_mm) : osa);
  auto hoa = std::make_shared<const HigherOrderWavefront>(w);
  return hoa->empty() ? nullptr : hoa;
}

std::optional<ZernikeWavefront> ZernikePreset(const std::string& name) {
  ZernikeWavefront w;
  w.pupil_mm = 6;
  if (name == "young")
    w.coefficients_um[OsaIndex(4, 0)] = 0.13;
  else if (name == "keratoconus")
    w.coefficients_um[OsaIndex(3, -1)] = -2.0;
  else
    return std::nullopt;
  return w;
}

std::vector<std::string> ZernikePresetNames() { return {"young", "keratoconus"}; }

double HigherOrderRms(const ZernikeWavefront& w) {
  double s = 0;
  for (const auto& [j, c] : w.coefficients_um)
    if (OsaOrders(j).first >= 3) s += c * c;
  return std::sqrt(s);
}

double TiltRms(const ZernikeWavefront& w) {
  double s = 0;
  for (const auto& [j, c] : w.coefficients_um)
    if (OsaOrders(j).first == 1) s += c * c;
  return std::sqrt(s);
}

bool HasOrderAboveTwo(const HigherOrderWavefront& w) { return HigherOrderRms(w.zernike()) > 0; }

}  // namespace lgtsim
