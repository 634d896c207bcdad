#include "app/video_output.h"

#include <gif_lib.h>
extern "C" {
#include <libavcodec/avcodec.h>
#include <libavformat/avformat.h>
#include <libavutil/opt.h>
#include <libswscale/swscale.h>
}
#include <fcntl.h>
#include <unistd.h>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <array>
#include <cerrno>
#include <climits>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <set>
#include <vector>

#include "app/messages.h"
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

// A number as it reads best: "24", "23.8".
std::string ShortText(double v) {
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%.3g", v);
  return buffer;
}

void CheckFrame(const cv::Mat& linear, cv::Size size, const std::string& target) {
  Require(linear.type() == CV_32FC3 && linear.size() == size,
          "animate: frame of " + std::to_string(linear.cols) + "x" + std::to_string(linear.rows) + " for '" +
              target + "', whose frames are " + std::to_string(size.width) + "x" +
              std::to_string(size.height));
}

// H.264 through FFmpeg's libavcodec and libavformat directly (Debian's FFmpeg
// 5.1, the one OpenCV's writer wraps): OpenCV 4.6's VideoWriter fixes x264's
// CRF at 23 (OPENCV_FFMPEG_WRITER_OPTIONS reaches the muxer, not the
// encoder: files at "crf;10" and "crf;35" were byte-identical), so a quality
// could not be chosen through it. x264 at CRF 51 (100 - Q) / 100, 4:2:0,
// limited-range BT.601 YUV tagged as such with sRGB transfer; without
// libx264, MPEG-4 part 2 at qscale 1 + 30 (100 - Q) / 100. Odd widths and
// heights are padded to even (4:2:0 needs even sizes) by repeating the last
// column or row, said on stderr and in the format the sidecar records.
class Mp4Writer final : public FrameWriter {
 public:
  Mp4Writer(const std::string& target, cv::Size size, double fps, int quality)
      : target_(target),
        tmp_(TemporaryPathFor(target).string()),
        size_(size),
        coded_((size.width + 1) & ~1, (size.height + 1) & ~1),
        pending_(tmp_, target) {
    if (coded_ != size_)
      Info(
          "animate: '%s' is %dx%d: the %dx%d frames are padded by repeating the last %s (4:2:0 needs even "
          "sizes)\n",
          target.c_str(), coded_.width, coded_.height, size_.width, size_.height,
          coded_.width != size_.width ? (coded_.height != size_.height ? "column and row" : "column")
                                      : "row");
    try {
      Open(fps, quality);
    } catch (...) {
      Close();
      throw;
    }
  }
  ~Mp4Writer() override { Close(); }
  void Add(const cv::Mat& linear) override {
    CheckFrame(linear, size_, target_);
    cv::Mat rgb = EncodeEightBit(linear);
    if (coded_ != size_)
      cv::copyMakeBorder(rgb, rgb, 0, coded_.height - size_.height, 0, coded_.width - size_.width,
                         cv::BORDER_REPLICATE);
    Check(av_frame_make_writable(frame_), "frame buffer");
    const uint8_t* src[1] = {rgb.data};
    const int stride[1] = {static_cast<int>(rgb.step[0])};
    sws_scale(sws_, src, stride, 0, coded_.height, frame_->data, frame_->linesize);
    frame_->pts = next_pts_++;
    Send(frame_);
  }
  void Commit() override {
    Send(nullptr);  // flush the encoder's delayed frames
    Check(av_write_trailer(fmt_), "trailer");
    Check(fmt_->pb->error, "write");
    Check(avio_closep(&fmt_->pb), "close");
    SyncFile();
    pending_.Commit();
  }
  std::string Format() const override {
    if (coded_ == size_) return format_;
    return format_ + ", padded to " + std::to_string(coded_.width) + "x" + std::to_string(coded_.height);
  }

 private:
  void Check(int err, const char* what) const {
    if (err >= 0) return;
    char text[AV_ERROR_MAX_STRING_SIZE] = {};
    av_strerror(err, text, sizeof text);
    throw RunTimeError("cannot write '" + target_ + "': FFmpeg " + what + ": " + text);
  }

  // The temporary's data on disk before the rename (a late ENOSPC or EIO shows here).
  void SyncFile() const {
    const int fd = ::open(tmp_.c_str(), O_RDONLY | O_CLOEXEC);
    const bool ok = fd >= 0 && ::fsync(fd) == 0;
    const int err = errno;
    if (fd >= 0) ::close(fd);
    if (!ok) throw RunTimeError("cannot write '" + target_ + "': " + std::strerror(err));
  }

  void Open(double fps, int quality) {
    av_log_set_level(AV_LOG_ERROR);  // not x264's settings on every run
    Check(avformat_alloc_output_context2(&fmt_, nullptr, "mp4", tmp_.c_str()), "mp4 muxer");
    const AVCodec* codec = avcodec_find_encoder_by_name("libx264");
    const bool h264 = codec != nullptr;
    if (!h264) codec = avcodec_find_encoder(AV_CODEC_ID_MPEG4);
    Require(codec != nullptr, "cannot write '" + target_ +
                                  "': this FFmpeg has neither libx264 nor an MPEG-4 encoder; write a .gif "
                                  "or a folder of PNG frames instead");
    stream_ = avformat_new_stream(fmt_, nullptr);
    codec_ = avcodec_alloc_context3(codec);
    Require(stream_ && codec_, "cannot write '" + target_ + "': out of memory");
    codec_->width = coded_.width;
    codec_->height = coded_.height;
    codec_->time_base = av_d2q(1 / fps, 100000);
    codec_->framerate = av_d2q(fps, 100000);
    codec_->pix_fmt = AV_PIX_FMT_YUV420P;
    codec_->color_range = AVCOL_RANGE_MPEG;
    codec_->colorspace = AVCOL_SPC_SMPTE170M;
    codec_->color_primaries = AVCOL_PRI_BT709;  // sRGB's primaries
    codec_->color_trc = AVCOL_TRC_IEC61966_2_1;
    if (fmt_->oformat->flags & AVFMT_GLOBALHEADER) codec_->flags |= AV_CODEC_FLAG_GLOBAL_HEADER;
    const int crf = static_cast<int>(std::lround(51.0 * (100 - quality) / 100));
    if (h264) {
      Check(av_opt_set_int(codec_->priv_data, "crf", crf, 0), "crf");
      format_ = "H.264 (libx264, CRF " + std::to_string(crf) + ")";
    } else {
      const int q = 1 + static_cast<int>(std::lround(30.0 * (100 - quality) / 100));
      codec_->flags |= AV_CODEC_FLAG_QSCALE;
      codec_->global_quality = FF_QP2LAMBDA * q;
      format_ = "MPEG-4 part 2 (qscale " + std::to_string(q) + ")";
    }
    Check(avcodec_open2(codec_, codec, nullptr), "encoder");
    Check(avcodec_parameters_from_context(stream_->codecpar, codec_), "stream");
    stream_->time_base = codec_->time_base;
    stream_->avg_frame_rate = codec_->framerate;
    Check(avio_open(&fmt_->pb, tmp_.c_str(), AVIO_FLAG_WRITE), "open");
    Check(avformat_write_header(fmt_, nullptr), "header");
    frame_ = av_frame_alloc();
    packet_ = av_packet_alloc();
    Require(frame_ && packet_, "cannot write '" + target_ + "': out of memory");
    frame_->format = codec_->pix_fmt;
    frame_->width = coded_.width;
    frame_->height = coded_.height;
    Check(av_frame_get_buffer(frame_, 0), "frame buffer");
    sws_ = sws_getContext(coded_.width, coded_.height, AV_PIX_FMT_RGB24, coded_.width, coded_.height,
                          AV_PIX_FMT_YUV420P, SWS_BICUBIC, nullptr, nullptr, nullptr);
    Require(sws_ != nullptr, "cannot write '" + target_ + "': no RGB to YUV conversion");
    // Full-range RGB in, limited-range BT.601 YUV out (what the tags say).
    sws_setColorspaceDetails(sws_, sws_getCoefficients(SWS_CS_ITU601), 1, sws_getCoefficients(SWS_CS_ITU601),
                             0, 0, 1 << 16, 1 << 16);
  }

  // Encodes `frame` (nullptr: the end) and writes the packets that come out.
  void Send(const AVFrame* frame) {
    Check(avcodec_send_frame(codec_, frame), "encode");
    for (;;) {
      const int err = avcodec_receive_packet(codec_, packet_);
      if (err == AVERROR(EAGAIN) || err == AVERROR_EOF) return;
      Check(err, "encode");
      packet_->duration = 1;  // one frame, in the codec's time base: the last frame counts in the length
      av_packet_rescale_ts(packet_, codec_->time_base, stream_->time_base);
      packet_->stream_index = stream_->index;
      Check(av_interleaved_write_frame(fmt_, packet_), "write");
    }
  }

  void Close() {
    sws_freeContext(sws_);
    sws_ = nullptr;
    av_packet_free(&packet_);
    av_frame_free(&frame_);
    avcodec_free_context(&codec_);
    if (fmt_ && fmt_->pb) avio_closep(&fmt_->pb);
    avformat_free_context(fmt_);
    fmt_ = nullptr;
  }

  std::string target_, tmp_, format_;
  cv::Size size_, coded_;
  PendingFile pending_;  // removes the temporary unless committed; closed before it goes (Close)
  AVFormatContext* fmt_ = nullptr;
  AVCodecContext* codec_ = nullptr;
  AVStream* stream_ = nullptr;
  AVFrame* frame_ = nullptr;
  AVPacket* packet_ = nullptr;
  SwsContext* sws_ = nullptr;
  int64_t next_pts_ = 0;
};

// giflib's median cut histograms 5 bits a channel and maps each pixel through
// that 32x32x32 grid (about 7 levels of 255 off on Motorcycle); two k-means
// (Lloyd) steps at 8 bits, each pixel to its nearest colour exactly, bring it
// to about 3 (hand-written: neither giflib, OpenCV nor FFmpeg's libavcodec
// offers a palette refinement).
void RefinePalette(const std::vector<cv::Mat>& rgb, int count, std::vector<GifColorType>& colours,
                   std::vector<GifByteType>& index) {
  const size_t n = index.size();
  std::vector<GifByteType> nearest(size_t{1} << 24);  // by colour: far fewer colours than pixels
  std::vector<bool> known(size_t{1} << 24);
  for (int step = 0; step < 3; ++step) {
    std::fill(known.begin(), known.end(), false);
    for (size_t i = 0; i < n; ++i) {
      const int r = rgb[0].data[i], g = rgb[1].data[i], b = rgb[2].data[i];
      const uint32_t key = (r << 16) | (g << 8) | b;
      if (!known[key]) {
        int best = INT32_MAX, best_c = 0;
        for (int c = 0; c < count; ++c) {
          const int dr = r - colours[c].Red, dg = g - colours[c].Green, db = b - colours[c].Blue;
          const int d = dr * dr + dg * dg + db * db;
          if (d < best) best = d, best_c = c;
        }
        nearest[key] = static_cast<GifByteType>(best_c);
        known[key] = true;
      }
      index[i] = nearest[key];
    }
    if (step == 2) break;  // the last pass only maps
    std::vector<std::array<double, 4>> sum(count, {0, 0, 0, 0});
    for (size_t i = 0; i < n; ++i) {
      std::array<double, 4>& s = sum[index[i]];
      s[0] += rgb[0].data[i], s[1] += rgb[1].data[i], s[2] += rgb[2].data[i], s[3] += 1;
    }
    for (int c = 0; c < count; ++c)
      if (sum[c][3] > 0)
        colours[c] = {static_cast<GifByteType>(std::lround(sum[c][0] / sum[c][3])),
                      static_cast<GifByteType>(std::lround(sum[c][1] / sum[c][3])),
                      static_cast<GifByteType>(std::lround(sum[c][2] / sum[c][3]))};
  }
}

// GIF through giflib: every frame a full, opaque image with its own palette
// (giflib's median cut, GifQuantizeBuffer, refined), so that each frame decodes alike
// (OpenImageIO's GIF writer makes the unchanged pixels of later frames
// transparent: readers then give the first frame as a palette image, the rest
// as RGBA). Delays are whole centiseconds: frame k lasts
// round(100 (k + 1) / fps) - round(100 k / fps) cs, so 24 fps alternates 4 and
// 5 cs (4, 4, 5, 4, 4, 4, ...) and plays 24 frames in exactly 1 s. Encoded
// in memory, written whole at the end by WriteFileDurably (giflib's own file
// writes go unchecked).
class GifWriter final : public FrameWriter {
 public:
  GifWriter(const std::string& target, cv::Size size, double fps)
      : target_(target),
        tmp_(TemporaryPathFor(target).string()),
        pending_(tmp_, target),
        size_(size),
        fps_(fps) {
    int err = 0;
    gif_ = EGifOpen(&encoded_, &AppendBytes, &err);
    if (gif_ == nullptr) throw RunTimeError("cannot write '" + target_ + "': " + GifErrorString(err));
    EGifSetGifVersion(gif_, true);
    Check(EGifPutScreenDesc(gif_, size.width, size.height, 8, 0, nullptr));
    // The NETSCAPE2.0 application extension: loop forever.
    static const GifByteType kNetscape[] = "NETSCAPE2.0";
    static const GifByteType kLoop[] = {1, 0, 0};
    Check(EGifPutExtensionLeader(gif_, APPLICATION_EXT_FUNC_CODE));
    Check(EGifPutExtensionBlock(gif_, 11, kNetscape));
    Check(EGifPutExtensionBlock(gif_, 3, kLoop));
    Check(EGifPutExtensionTrailer(gif_));
  }
  ~GifWriter() override {
    int err = 0;
    if (gif_ != nullptr) EGifCloseFile(gif_, &err);
  }
  void Add(const cv::Mat& linear) override {
    CheckFrame(linear, size_, target_);
    std::vector<cv::Mat> rgb;
    cv::split(EncodeEightBit(linear), rgb);  // contiguous planes
    const int w = size_.width, h = size_.height;
    std::vector<GifByteType> index(static_cast<size_t>(w) * h);
    std::vector<GifColorType> colours(256);
    int count = 256;
    Check(
        GifQuantizeBuffer(w, h, &count, rgb[0].data, rgb[1].data, rgb[2].data, index.data(), colours.data()));
    RefinePalette(rgb, count, colours, index);
    const std::unique_ptr<ColorMapObject, void (*)(ColorMapObject*)> map(
        GifMakeMapObject(256, colours.data()), GifFreeMapObject);
    if (map == nullptr) throw RunTimeError("cannot write '" + target_ + "': out of memory");
    const int delay =
        static_cast<int>(std::lround(100.0 * (frames_ + 1) / fps_) - std::lround(100.0 * frames_ / fps_));
    ++frames_;
    delays_.insert(delay);
    GraphicsControlBlock gcb{DISPOSAL_UNSPECIFIED, false, delay, NO_TRANSPARENT_COLOR};
    GifByteType ext[4];
    EGifGCBToExtension(&gcb, ext);
    Check(EGifPutExtension(gif_, GRAPHICS_EXT_FUNC_CODE, 4, ext));
    Check(EGifPutImageDesc(gif_, 0, 0, w, h, false, map.get()));
    for (int y = 0; y < h; ++y) Check(EGifPutLine(gif_, index.data() + static_cast<size_t>(y) * w, w));
  }
  void Commit() override {
    int err = 0;
    const int ok = EGifCloseFile(gif_, &err);
    gif_ = nullptr;
    if (ok != GIF_OK) throw RunTimeError("cannot write '" + target_ + "': " + GifErrorString(err));
    WriteFileDurably(
        tmp_, {std::string_view(reinterpret_cast<const char*>(encoded_.data()), encoded_.size())}, target_);
    pending_.Commit();
  }
  std::string Format() const override {
    std::string d;
    for (int cs : delays_) d += (d.empty() ? "" : "/") + std::to_string(cs);
    return "GIF (delays of " + d + " cs, " + ShortText(100.0 * frames_ / std::max(1, TotalCs())) + " fps)";
  }

 private:
  void Check(int status) const {
    if (status == GIF_ERROR)
      throw RunTimeError("cannot write '" + target_ + "': " + GifErrorString(gif_ ? gif_->Error : 0));
  }
  int TotalCs() const { return static_cast<int>(std::lround(100.0 * frames_ / fps_)); }
  static int AppendBytes(GifFileType* gif, const GifByteType* data, int n) {
    auto* out = static_cast<std::vector<GifByteType>*>(gif->UserData);
    out->insert(out->end(), data, data + n);
    return n;
  }

  std::string target_, tmp_;
  PendingFile pending_;
  cv::Size size_;
  double fps_;
  std::vector<GifByteType> encoded_;
  GifFileType* gif_ = nullptr;
  int frames_ = 0;
  std::set<int> delays_;
};

// PNG frames in a hidden temporary folder, renamed onto the target at the
// end; registered, so a caught signal removes the folder and its frames.
class PngFolderWriter final : public FrameWriter {
 public:
  PngFolderWriter(const std::string& target, cv::Size size)
      : target_(Trimmed(target)),
        tmp_(TemporaryPathFor(Trimmed(target))),
        registered_(tmp_, TemporaryKind::kFolder),
        size_(size) {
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
    try {
      WriteImage((tmp_ / name).string(), linear, true);
    } catch (const Error& e) {  // named by the folder asked for, not the hidden temporary
      const std::string what = e.what();
      const size_t why = what.find("': ");
      throw Error("cannot write '" + target_ + "' (" + name +
                      "): " + (why == std::string::npos ? what : what.substr(why + 3)),
                  e.kind());
    }
  }
  void Commit() override {
    std::error_code ec;
    fs::rename(tmp_, target_, ec);  // onto a missing or empty folder
    if (ec) throw RunTimeError("cannot write '" + target_ + "': " + ec.message());
    done_ = true;
  }
  std::string Format() const override { return "PNG frames"; }

 private:
  std::string target_;
  fs::path tmp_;
  RegisteredTemporary registered_;  // before the folder exists: a signal at any point removes it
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

std::unique_ptr<FrameWriter> OpenFrameWriter(const std::string& path, cv::Size size, double fps,
                                             int quality) {
  Require(quality >= 1 && quality <= 100, "--quality must be 1..100, got " + std::to_string(quality));
  switch (VideoKindOf(path)) {
    case VideoKind::kMp4: return std::make_unique<Mp4Writer>(path, size, fps, quality);
    case VideoKind::kGif: return std::make_unique<GifWriter>(path, size, fps);
    case VideoKind::kPngFolder: return std::make_unique<PngFolderWriter>(path, size);
  }
  throw Error("cannot write '" + path + "'");
}

}  // namespace lgtsim::cli
