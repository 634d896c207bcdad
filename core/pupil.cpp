#include "core/pupil.h"

#include <cmath>
#include <cstdlib>
#include <numbers>

#include "core/error.h"

namespace lgtsim {

int LatticePointsInDisc(int n) {
  Require(n >= 0 && n <= (1 << 15),
          "the pupil grid radius must be in 0..32768 steps, got " + std::to_string(n));
  // Row j holds the i with i^2 <= n^2 - j^2: 2 floor(sqrt(n^2 - j^2)) + 1 points.
  const int64_t n2 = int64_t(n) * n;
  int64_t count = 0;
  for (int64_t j = -n; j <= n; ++j) {
    const int64_t r2 = n2 - j * j;
    int64_t i = static_cast<int64_t>(std::sqrt(double(r2)));
    while (i * i > r2) --i;
    while ((i + 1) * (i + 1) <= r2) ++i;
    count += 2 * i + 1;
  }
  return static_cast<int>(count);
}

PupilGrid MakePupilGrid(int requested) {
  Require(requested >= 1 && requested <= kMaxPupilRays, "the pupil grid takes 1 to " +
                                                            std::to_string(kMaxPupilRays) + " rays, got " +
                                                            std::to_string(requested));
  int best = 0, best_count = 1;
  for (int n = 1;; ++n) {
    const int c = LatticePointsInDisc(n);
    if (std::abs(c - requested) <= std::abs(best_count - requested)) best = n, best_count = c;
    if (c > requested) break;
  }
  PupilGrid g;
  g.radius_steps = best;
  const int n = best;
  for (int j = -n; j <= n; ++j)
    for (int i = -n; i <= n; ++i)
      if (i * i + j * j <= n * n)
        g.points.emplace_back(n == 0 ? 0.0 : double(i) / n, n == 0 ? 0.0 : double(j) / n);
  return g;
}

DiscPoint ConcentricDisc(double u, double v) {
  const double a = 2 * u - 1, b = 2 * v - 1;
  if (a == 0 && b == 0) return {0, 0};
  double r, theta;
  if (std::abs(a) > std::abs(b)) {
    r = a;
    theta = std::numbers::pi / 4 * (b / a);
  } else {
    r = b;
    theta = std::numbers::pi / 2 - std::numbers::pi / 4 * (a / b);
  }
  return {r * std::cos(theta), r * std::sin(theta)};
}

uint64_t Hash64(uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

double UniformFromHash(uint64_t h) { return (h >> 11) * (1.0 / 9007199254740992.0); }

std::vector<DiscPoint> StratifiedPupil(int spp, uint64_t seed, uint64_t pixel) {
  Require(
      spp >= 1 && spp <= kMaxPupilRays,
      "samples per pixel must be in 1.." + std::to_string(kMaxPupilRays) + ", got " + std::to_string(spp));
  // 64-bit strata arithmetic: k * k and start + i * stride stay exact.
  const int64_t k = static_cast<int64_t>(std::ceil(std::sqrt(double(spp))));
  const uint64_t base = Hash64(seed ^ Hash64(pixel + 0x51ed27ull));
  // A per-pixel random rotation of the strata order decorrelates which strata
  // are left out when spp is not a square.
  const int64_t strata = k * k;
  const int64_t start = static_cast<int64_t>(Hash64(base) % uint64_t(strata));
  const int64_t stride = [&] {  // a stride coprime with strata visits every stratum once
    int64_t s = 1 + static_cast<int64_t>(Hash64(base + 1) % uint64_t(strata));
    auto gcd = [](int64_t a, int64_t b) {
      while (b) {
        int64_t t = a % b;
        a = b;
        b = t;
      }
      return a;
    };
    while (gcd(s, strata) != 1) ++s;
    return s;
  }();
  std::vector<DiscPoint> pts;
  pts.reserve(spp);
  for (int i = 0; i < spp; ++i) {
    const int64_t cell = (start + i * stride) % strata;
    const int64_t cx = cell % k, cy = cell / k;
    const uint64_t h = Hash64(base + 2 + 2 * uint64_t(i));
    const double u = (cx + UniformFromHash(h)) / k;
    const double v = (cy + UniformFromHash(Hash64(h))) / k;
    pts.push_back(ConcentricDisc(u, v));
  }
  return pts;
}

}  // namespace lgtsim
