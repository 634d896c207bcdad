// Microbenchmarks of the light-gathering tree on Motorcycle (741x500, 14
// planes, 317 rays, S = 3 D, pupil 4 mm): tree build, the packet gather (also
// at 2x, 1482x1000), the scalar flat walk, and the paper's literal recursive
// gather they replace. Threads: TBB's default (all cores); pin with taskset
// for one-core figures. Scene from
// the environment's LGTSIM_SCENE (a Middlebury folder), else CMake's
// LGTSIM_SCENE_DIR (the shared copy, or data/motorcycle from
// scripts/fetch_motorcycle.py).
//   build/bench/lgt_bench [--benchmark_filter=...]
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <string>

#include "core/scene.h"
#include "lgt/light_gathering_tree.h"
#include "lgt/render.h"

namespace {

using namespace lgtsim;

struct Fixture {
  explicit Fixture(int upscale = 1);
  RgbdScene scene;
  Eye eye;
  PlaneStack stack{DepthPlanes{1, 1, 1}, {}};
  LightGatheringTree tree;
};

Fixture::Fixture(int upscale) {
  const char* dir = std::getenv("LGTSIM_SCENE");
  scene = Upscale(LoadMiddlebury(dir ? dir : LGTSIM_SCENE_DIR), upscale);
  eye.refraction = {3, 0, 0};
  eye.pupil_mm = 4;
  stack = MakePlaneStack(scene, 14);
  tree = BuildTree(eye, MakePupilGrid(317), stack.planes, scene.focal_px);
}

const Fixture& Get() {
  static const Fixture f;
  return f;
}

void BM_BuildTree(benchmark::State& state) {
  const Fixture& f = Get();
  const PupilGrid grid = MakePupilGrid(317);
  for (auto _ : state) benchmark::DoNotOptimize(BuildTree(f.eye, grid, f.stack.planes, f.scene.focal_px));
  state.counters["nodes"] = f.tree.node_count();
}
BENCHMARK(BM_BuildTree)->Unit(benchmark::kMillisecond);

void BM_Gather(benchmark::State& state) {
  const Fixture& f = Get();
  for (auto _ : state) benchmark::DoNotOptimize(Gather(f.tree, f.scene.color, f.stack));
  state.counters["Mpixel/s"] = benchmark::Counter(f.scene.width() * f.scene.height() * 1e-6,
                                                  benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_Gather)->Unit(benchmark::kMillisecond)->UseRealTime();

// The paper's frame size: Motorcycle upscaled 2x (1482x1000), f_px doubled.
void BM_Gather2x(benchmark::State& state) {
  static const Fixture f(2);
  for (auto _ : state) benchmark::DoNotOptimize(Gather(f.tree, f.scene.color, f.stack));
  state.counters["nodes"] = f.tree.node_count();
  state.counters["Mpixel/s"] = benchmark::Counter(f.scene.width() * f.scene.height() * 1e-6,
                                                  benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_Gather2x)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_GatherScalar(benchmark::State& state) {
  const Fixture& f = Get();
  for (auto _ : state)
    benchmark::DoNotOptimize(Gather(f.tree, f.scene.color, f.stack, {}, TreeKernel::kScalar));
  state.counters["Mpixel/s"] = benchmark::Counter(f.scene.width() * f.scene.height() * 1e-6,
                                                  benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_GatherScalar)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_GatherRecursive(benchmark::State& state) {
  const Fixture& f = Get();
  for (auto _ : state) benchmark::DoNotOptimize(GatherRecursive(f.tree, f.scene.color, f.stack));
  state.counters["Mpixel/s"] = benchmark::Counter(f.scene.width() * f.scene.height() * 1e-6,
                                                  benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_GatherRecursive)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
