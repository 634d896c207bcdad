#include "app/video_output.h"

#include <OpenImageIO/imageio.h>
#include <unistd.h>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include <cmath>
#include <cstdio>
#include <filesystem>

#include "core/error.h"
#include "core/image.h"
#include "core/text_io.h"

namespace lgtsim::cli {

namespace fs = std::filesystem;

namespace {

std::string LowerExtension(const std::string& path) {
  std::string e = fs::path(path).extension().string();
  for (char& c : e) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return e;
}

bool NamesFolder(const std::string& path) {
  return !path.empty() && (path.back() == '/' || fs::path(path).extension().empty());
}

// The target without a trailing '/', for renames and sidecars.
std::string Trimmed(std::string path) {
  while (path.size() > 1 && path.back() == '/') path.pop_back();
  return path;
}

void CheckFrame(const cv::Mat& linear, cv::Size size, const std::string& target) {
  Require(linear.type() == CV_32FC3 && linear.size() == size,
          "animate: frame of " + std::to_string(linear.cols) + "x" + std::to_string(linear.rows) + " for '" +
              target + "', whose frames are " + std::to_string(size.width) + "x" +
              std::to_string(size.height));
}

class Mp4Writer final : public FrameWriter {
 public:
  Mp4Writer(const std::string& target, cv::Size size, double fps)
      : target_(target), tmp_(TemporaryPathFor(target).string()), size_(size), pending_(tmp_, target) {
    const std::string& tmp = tmp_;
    for (const char* code : {"avc1", "mp4v"}) {
      if (writer_.open(tmp, cv::CAP_FFMPEG, cv::VideoWriter::fourcc(code[0], code[1], code[2], code[3]), fps,
                       size) &&
          writer_.isOpened()) {
        format_ = std::string(code[0] == 'a' ? "H.264" : "MPEG-4 part 2") + " (" + code + ")";
        return;
      }
      std::remove(tmp.c_str());  // a failed open may leave an empty file
    }
    throw Error("cannot write '" + target +
                "': OpenCV's video writer (FFmpeg backend) opens neither H.264 (avc1) nor "
                "MPEG-4 (mp4v) for " +
                std::to_string(size.width) + "x" + std::to_string(size.height) +
                " frames; write a .gif or a folder of PNG frames instead");
  }
  void Add(const cv::Mat& linear) override {
    CheckFrame(linear, size_, target_);
    cv::Mat bgr;
    cv::cvtColor(EncodeEightBit(linear), bgr, cv::COLOR_RGB2BGR);
    writer_.write(bgr);
  }
  void Commit() override {
    writer_.release();
    pending_.Commit();
  }
  std::string Format() const override { return format_; }

 private:
  std::string target_, tmp_, format_;
  cv::Size size_;
  PendingFile pending_;     // removes the temporary unless committed
  cv::VideoWriter writer_;  // closed before pending_ goes
};

class GifWriter final : public FrameWriter {
 public:
  GifWriter(const std::string& target, cv::Size size, double fps)
      : target_(target),
        tmp_(TemporaryPathFor(target).string()),
        pending_(tmp_, target),
        spec_(size.width, size.height, 3, OIIO::TypeDesc::UINT8),
        out_(OIIO::ImageOutput::create(tmp_)) {
    Require(out_ != nullptr,
            "cannot write '" + target + "': this OpenImageIO has no GIF writer (" + OIIO::geterror() + ")");
    Require(out_->supports("appendsubimage") != 0,
            "cannot write '" + target + "': this OpenImageIO's GIF writer cannot append frames");
    const int rate[2] = {static_cast<int>(std::lround(fps * 1000)), 1000};
    spec_.attribute("FramesPerSecond", OIIO::TypeRational, rate);
    spec_.attribute("oiio:Movie", 1);
  }
  ~GifWriter() override {
    if (out_ && opened_) out_->close();
  }
  void Add(const cv::Mat& linear) override {
    CheckFrame(linear, cv::Size(spec_.width, spec_.height), target_);
    const cv::Mat rgb = EncodeEightBit(linear);
    const bool ok =
        out_->open(tmp_, spec_, opened_ ? OIIO::ImageOutput::AppendSubimage : OIIO::ImageOutput::Create) &&
        out_->write_image(OIIO::TypeDesc::UINT8, rgb.data);
    opened_ = true;
    Require(ok, "cannot write '" + target_ + "': " + out_->geterror());
  }
  void Commit() override {
    const bool ok = out_->close();
    opened_ = false;
    Require(ok, "cannot write '" + target_ + "': " + out_->geterror());
    pending_.Commit();
  }
  std::string Format() const override { return "GIF"; }

 private:
  std::string target_, tmp_;
  PendingFile pending_;
  OIIO::ImageSpec spec_;
  std::unique_ptr<OIIO::ImageOutput> out_;
  bool opened_ = false;
};

// PNG frames in a hidden temporary folder, renamed onto the target at the end.
class PngFolderWriter final : public FrameWriter {
 public:
  PngFolderWriter(const std::string& target, cv::Size size)
      : target_(Trimmed(target)), tmp_(TemporaryPathFor(Trimmed(target))), size_(size) {
    fs::create_directory(tmp_);
  }
  ~PngFolderWriter() override {
    std::error_code ec;
    if (!done_) fs::remove_all(tmp_, ec);
  }
  void Add(const cv::Mat& linear) override {
    CheckFrame(linear, size_, target_);
    char name[32];
    std::snprintf(name, sizeof name, "frame_%05d.png", count_++);
    WriteImage((tmp_ / name).string(), linear, true);
  }
  void Commit() override {
    std::error_code ec;
    fs::rename(tmp_, target_, ec);  // onto a missing or empty folder
    Require(!ec, "cannot write '" + target_ + "': " + ec.message());
    done_ = true;
  }
  std::string Format() const override { return "PNG frames"; }

 private:
  std::string target_;
  fs::path tmp_;
  cv::Size size_;
  int count_ = 0;
  bool done_ = false;
};

}  // namespace

VideoKind VideoKindOf(const std::string& path) {
  if (NamesFolder(path)) return VideoKind::kPngFolder;
  const std::string e = LowerExtension(path);
  if (e == ".mp4") return VideoKind::kMp4;
  if (e == ".gif") return VideoKind::kGif;
  throw Error("cannot write '" + path + "': unknown output extension '" + e +
              "' (animate writes .mp4, .gif, or a folder of PNG frames: a name ending in '/')");
}

void RequireWritableVideoPath(const std::string& path) {
  Require(!path.empty(), "empty output name");
  const VideoKind kind = VideoKindOf(path);
  const std::string target = Trimmed(path);
  const fs::path dir = fs::path(target).parent_path();
  Require(dir.empty() || fs::is_directory(dir),
          "cannot write '" + path + "': folder '" + dir.string() + "' does not exist");
  Require(::access(dir.empty() ? "." : dir.c_str(), W_OK) == 0,
          "cannot write '" + path + "': folder '" + (dir.empty() ? std::string(".") : dir.string()) +
              "' is not writable");
  std::error_code ec;
  if (kind == VideoKind::kPngFolder) {
    Require(!fs::exists(target, ec) || (fs::is_directory(target, ec) && fs::is_empty(target, ec)),
            "cannot write '" + path +
                "': it exists and is not an empty folder (animate does not overwrite frames)");
  } else {
    Require(!fs::is_directory(target, ec), "cannot write '" + path + "': it is a folder");
  }
}

std::unique_ptr<FrameWriter> OpenFrameWriter(const std::string& path, cv::Size size, double fps) {
  switch (VideoKindOf(path)) {
    case VideoKind::kMp4: return std::make_unique<Mp4Writer>(path, size, fps);
    case VideoKind::kGif: return std::make_unique<GifWriter>(path, size, fps);
    case VideoKind::kPngFolder: return std::make_unique<PngFolderWriter>(path, size);
  }
  throw Error("cannot write '" + path + "'");
}

}  // namespace lgtsim::cli
