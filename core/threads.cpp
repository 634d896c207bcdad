#include "core/threads.h"

#include <OpenImageIO/imageio.h>
#include <tbb/global_control.h>

#include <opencv2/core.hpp>

#include <memory>
#include <mutex>
#include <string>

#include "core/error.h"

namespace lgtsim {
namespace {
std::mutex thread_count_mutex;
std::unique_ptr<tbb::global_control> tbb_limit;
}  // namespace

void SetThreadCount(int threads) {
  Require(threads >= 0 && threads <= kMaxThreads,
          "thread count must be 0 (all cores) to 1024, got " + std::to_string(threads));
  const std::lock_guard<std::mutex> lock(thread_count_mutex);
  tbb_limit.reset();
  if (threads > 0)
    tbb_limit = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism, threads);
  OIIO::attribute("threads", threads);                          // 0: all cores
  OIIO::attribute("exr_threads", threads == 1 ? -1 : threads);  // -1: no OpenEXR pool
  cv::setNumThreads(threads == 0 ? -1 : threads);               // -1: default
}

}  // namespace lgtsim
