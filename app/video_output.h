// The files `lgtsim animate` writes its frames to, chosen by the output's
// name: .mp4 through FFmpeg's libavcodec (H.264 by libx264 at a chosen
// quality, else MPEG-4 part 2; 4:2:0, odd sizes padded to even), .gif through
// giflib (each frame opaque with its own palette; delays are whole
// centiseconds, alternated to average the asked rate), or a folder of PNG frames (a name ending in '/' or
// with no extension: frame_00000.png ..., 8-bit sRGB exactly as `render -o x.png` writes it). Each is written
// to a hidden temporary beside the target and renamed into place by Commit, so a failure leaves no partial
// file and never touches an existing one.
#pragma once
#include <opencv2/core.hpp>

#include <memory>
#include <string>

namespace lgtsim::cli {

enum class VideoKind { kMp4, kGif, kPngFolder };

// The kind of output `path` names; throws naming the known extensions.
VideoKind VideoKindOf(const std::string& path);
// Throws, before any work, unless `path` can be written: a known kind, an
// existing folder to hold it, and for a PNG folder no existing one with files in it.
void RequireWritableVideoPath(const std::string& path);

class FrameWriter {
 public:
  virtual ~FrameWriter() = default;
  // Appends a frame: linear RGB CV_32FC3, every frame the size of the first.
  virtual void Add(const cv::Mat& linear) = 0;
  // Finishes the temporary and renames it onto the target.
  virtual void Commit() = 0;
  // What was written, for the sidecar: "H.264 (avc1)", "GIF", "PNG frames".
  virtual std::string Format() const = 0;
};

// x264's default CRF 23 as a --quality: CRF = 51 (100 - quality) / 100, rounded.
inline constexpr int kDefaultVideoQuality = 55;

// Opens the writer for `path` (its temporary); frames of `size` at `fps`.
// `quality` (1..100, higher is closer to the frames, larger) sets the MP4
// encoder's quality; GIF and PNG have none to set.
std::unique_ptr<FrameWriter> OpenFrameWriter(const std::string& path, cv::Size size, double fps,
                                             int quality = kDefaultVideoQuality);

}  // namespace lgtsim::cli
