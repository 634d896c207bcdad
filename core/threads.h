// How many threads lgtsim may use, as one setting for every library that
// runs its own pool: TBB (lgtsim's parallel loops), OpenCV (image
// operations such as the pyramid's resizes) and OpenImageIO with OpenEXR
// (file encode and decode). A limit on TBB alone let a "one-thread" process
// (`--threads 1`, a Dask worker of one thread) still spread its image I/O
// over every core. Results do not depend on the count.
#pragma once

namespace lgtsim {

inline constexpr int kMaxThreads = 1024;
// 1 .. kMaxThreads: at most that many threads in each pool; 0: each
// library's default (all cores). Throws on anything else. Process-wide.
void SetThreadCount(int threads);

}  // namespace lgtsim
