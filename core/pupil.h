// Sampling the pupil disc (optics-model.md, "Pupil sampling"). Points are on
// the unit disc in the axis frame; TraceEyeRays scales them to the pupil and
// rotates them by the axis.
//
// PupilGrid: the light-gathering tree's regular square lattice, centred on the
// pupil centre, boundary included: the points (i, j) / n with i^2 + j^2 <= n^2.
// A requested ray count picks the radius n (in lattice steps) whose count is
// closest (ties to the larger); n = 10 gives 317 rays. Every ray weighs 1/NR.
//
// StratifiedPupil: jittered strata mapped uniformly onto the disc with
// Shirley and Chiu's concentric map, for the ray tracer's converged references.
// The strata form a k x k square with k = ceil(sqrt(spp)) of which the first
// spp (in a scrambled order) are used; jitter comes from a counter-based hash
// of (seed, pixel, sample), so it is reproducible and thread-count independent.
#pragma once
#include <cstdint>
#include <utility>
#include <vector>

namespace lgtsim {

using DiscPoint = std::pair<double, double>;

struct PupilGrid {
  int radius_steps = 0;           // n
  std::vector<DiscPoint> points;  // row by row, y' from -n to n, x' from -n to n
  int count() const { return static_cast<int>(points.size()); }
};

// The most rays a pupil grid or a pixel's stratified samples may have: 2^20
// (a grid radius of 578 steps). Beyond it the counts are no longer a model
// choice, and their arithmetic would near int's range.
inline constexpr int kMaxPupilRays = 1 << 20;

// Number of lattice points with i^2 + j^2 <= n^2 (Gauss's circle problem);
// 0 <= n <= 2^15.
int LatticePointsInDisc(int radius_steps);
// The grid whose count is closest to `requested_rays` (1..kMaxPupilRays).
PupilGrid MakePupilGrid(int requested_rays);

// Shirley-Chiu concentric map of the unit square onto the unit disc.
DiscPoint ConcentricDisc(double u, double v);

// A well-mixed 64-bit hash (splitmix64 finaliser) and a uniform double in [0, 1).
uint64_t Hash64(uint64_t x);
double UniformFromHash(uint64_t h);

// `spp` (1..kMaxPupilRays) stratified jittered points on the unit disc for one pixel.
std::vector<DiscPoint> StratifiedPupil(int spp, uint64_t seed, uint64_t pixel_index);

}  // namespace lgtsim
