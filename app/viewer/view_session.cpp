#include "app/viewer/view_session.h"

#include <jpeglib.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <charconv>
#include <chrono>
#include <cmath>
#include <csetjmp>
#include <cstdio>
#include <cstdlib>
#include <limits>

#include "core/error.h"
#include "core/image.h"
#include "core/timer.h"
#include "core/worn_lens.h"
#include "core/zernike.h"
#include "lgt/point_spread.h"

namespace lgtsim::viewer {

namespace {

constexpr size_t kMaxValueChars = 200;   // a prescription is some 20 characters
constexpr double kMaxFrameSeconds = 20;  // the estimate a frame may have (MakeRenderSettings refuses beyond)
constexpr int kMaxPsfSide = 301;         // the PSF panel's largest image (odd: the point at its centre)

// The shortest text that reads back as `v` (0.1 stays "0.1").
std::string Text(double v) {
  char buf[40];
  const auto [end, ec] = std::to_chars(buf, buf + sizeof buf, v);
  return ec == std::errc() ? std::string(buf, end) : std::to_string(v);
}

// The keys of flags that take no value (--lca): true or false.
bool IsSwitch(const std::string& key) { return key == "lca" || key == "diffraction"; }

// A JSON value as its flag's text: numbers as written, strings as given, a
// switch's true as "true" (Apply takes false as null).
std::string FlagText(const std::string& key, const nlohmann::json& v) {
  if (IsSwitch(key)) {
    Require(v.is_boolean(), key + ": expected true, false or null, got " + std::string(v.type_name()));
    return "true";
  }
  // Unsigned first: nlohmann's is_number_integer() is true of unsigned values
  // too, and 2^64 - 1 read as long long would be -1.
  if (v.is_number_unsigned()) return std::to_string(v.get<unsigned long long>());
  if (v.is_number_integer()) return std::to_string(v.get<long long>());
  if (v.is_number_float()) {
    const double d = v.get<double>();
    Require(d == 0 || std::abs(d) >= std::numeric_limits<double>::min(),
            key + ": " + Text(d) + " is below the smallest normal number; give 0 or a value in range");
    return Text(d);
  }
  Require(v.is_string(), key + ": expected a number, a string or null, got " + std::string(v.type_name()));
  const std::string& s = v.get_ref<const std::string&>();
  Require(s.size() <= kMaxValueChars, key + ": a value of " + std::to_string(s.size()) +
                                          " characters (at most " + std::to_string(kMaxValueChars) + ")");
  return s;
}

std::string KeyList() {
  std::string names;
  for (const auto& [key, flag] : MessageKeys()) names += (names.empty() ? "" : ", ") + key;
  return names;
}

// The values set on the eye's and the model's fields (view/parameters.h),
// each checked by its field as the CLI checks its flag, and the switches
// --lca and --diffraction. (A message's "zernike" is checked against the
// presets and the command line's file in Apply: a file path from the network
// would read the server's files.)
void SetFields(const std::map<std::string, std::string>& values, cli::EyeArgs& eye, cli::RenderArgs& model,
               RenderExtras& extras) {
  for (const auto& [key, text] : values) {
    if (key == "lca" || key == "diffraction") {
      Require(text == "true", key + ": expected true, false or null, got '" + text + "'");
      (key == "lca" ? extras.lca : extras.diffraction) = true;
    } else if (const auto* f = FindField(EyeFields(), key)) {
      SetField(*f, eye, text);
    } else {
      SetField(*FindField(ModelFields(), key), model, text);
    }
  }
  Require(model.planes != "auto" && model.rays != "auto",
          "planes, rays: the viewer takes counts ('auto' is lgtsim render's)");
  model.max_seconds = kMaxFrameSeconds;  // a frame, not a batch job: refused beyond (view/cost_budget.h)
  extras.crop_border = model.border == "crop";
  extras.budget = {model.max_seconds, model.max_memory_gb};
}

// The object distance behind each displayed pixel: the input's depth, moved
// by the worn lens's magnification exactly as SceneThroughLens moves it.
std::shared_ptr<const cv::Mat> DistanceThroughLens(const RgbdScene& input, const TrialLens& lens) {
  auto out = std::make_shared<cv::Mat>();
  const cv::Matx23d map = WornLensMagnificationMap(lens, input.depth_m.size());
  cv::warpAffine(input.depth_m, *out, cv::Mat(map), input.depth_m.size(), cv::INTER_NEAREST,
                 cv::BORDER_REPLICATE);
  return out;
}

// A value CLI11 accepted, read back as a double: strtod, which (unlike
// std::stod) takes a subnormal such as 1e-320 without throwing.
double ParsedNumber(const std::string& text) { return std::strtod(text.c_str(), nullptr); }

double ValueOr(const std::map<std::string, std::string>& v, const std::string& key, double fallback) {
  const auto it = v.find(key);
  return it == v.end() ? fallback : ParsedNumber(it->second);
}

}  // namespace

const std::map<std::string, std::string>& MessageKeys() {
  static const std::map<std::string, std::string> keys = [] {
    std::map<std::string, std::string> k;
    for (const auto& f : EyeFields()) k[f.name] = "--" + f.name;
    for (const auto& f : ModelFields()) k[f.name] = "--" + f.name;
    k["lca"] = "--lca";  // the switches beside the table (app/lca_render.h)
    k["diffraction"] = "--diffraction";
    return k;
  }();
  return keys;
}

nlohmann::json ControlRanges() {
  // The sliders' ends: each numeric field's range; what is accepted is decided by its check.
  nlohmann::json ranges = nlohmann::json::object();
  auto add = [&](const auto& fields) {
    for (const auto& f : fields) {
      using Kind = FieldCheck::Kind;
      const Kind k = f.check.kind;
      if (k == Kind::kRange || k == Kind::kNumberOrAuto || k == Kind::kWholeRange || k == Kind::kCountOrAuto)
        ranges[f.name] = {f.check.lo, f.check.hi};
      if (k == Kind::kChoice) ranges[f.name] = f.check.choices;
    }
  };
  add(EyeFields());
  add(ModelFields());
  return ranges;
}

nlohmann::json StateJson(const ViewState& s) {
  const Refraction& r = s.eye.refraction;
  nlohmann::json j = {{"type", "state"},
                      {"seq", s.seq},
                      {"params", s.values},
                      {"gather", Name(s.settings.model)},
                      {"warnings", s.notes.warnings},
                      {"focus", nullptr}};
  j["eye"] = {{"sphere_D", r.sphere_D},
              {"cylinder_D", r.cylinder_D},
              {"axis_deg", r.axis_deg},
              {"pupil_mm", s.eye.pupil_mm},
              {"accommodation_D", s.eye.accommodation_D}};
  if (s.notes.worn_lens)
    j["eye_without_lens"] = {{"sphere_D", s.notes.eye_error.sphere_D},
                             {"cylinder_D", s.notes.eye_error.cylinder_D},
                             {"axis_deg", s.notes.eye_error.axis_deg}};
  if (const auto& p = s.notes.focus) {
    j["focus"] = {
        {"distance_m", ValueOr(s.values, "focus", 0)},
        {"target_D", p->target_D},
        {"accommodation_needed_D", p->needed_D},
        {"accommodation_D", p->accommodation_D},
        {"amplitude_D", p->amplitude_D < 0 ? nlohmann::json(nullptr) : nlohmann::json(p->amplitude_D)},
        {"residual_defocus_D", p->target_defocus_D},
        {"reached", p->reached()},
        {"pixel", nullptr}};
    if (s.focus_pixel) j["focus"]["pixel"] = {s.focus_pixel->x, s.focus_pixel->y};
  }
  return j;
}

ViewParameters::ViewParameters(std::shared_ptr<const RgbdScene> scene,
                               std::map<std::string, std::string> initial)
    : input_(std::move(scene)), input_distance_(std::make_shared<const cv::Mat>(input_->depth_m)) {
  for (const auto& [key, text] : initial)
    Require(MessageKeys().count(key), "unknown viewer parameter '" + key + "' (keys: " + KeyList() + ")");
  zernike_choices_ = ZernikePresetNames();
  if (const auto it = initial.find("zernike"); it != initial.end() && !ZernikePreset(it->second))
    zernike_choices_.push_back(it->second);
  double nearest = 0;
  cv::minMaxLoc(input_->depth_m, &nearest);
  nearest_m_ = static_cast<float>(nearest);
  current_ = Resolve(std::move(initial), std::nullopt);
}

std::shared_ptr<const ViewState> ViewParameters::Resolve(std::map<std::string, std::string> values,
                                                         std::optional<cv::Point> focus_pixel) const {
  cli::EyeArgs eye_args;
  cli::RenderArgs model;
  auto s = std::make_shared<ViewState>();
  SetFields(values, eye_args, model, s->extras);
  s->eye = cli::MakeEye(eye_args, &s->notes);
  s->settings = cli::MakeRenderSettings(model, *input_, &s->eye);
  if (s->extras.diffraction)  // as the held renderer will, before the state is accepted
    RequireWithinBudget("render", EstimateAiry(s->eye.pupil_mm, input_->focal_px), s->extras.budget,
                        "leave out --diffraction at this focal length");
  s->scene = input_;  // the frame renderer resamples it through the lens, off this thread
  if (const std::optional<TrialLens>& lens = s->notes.worn_lens) {
    Require(lens->vertex_m == 0 || nearest_m_ > lens->vertex_m,
            "the scene has a point at or before the worn lens's vertex distance");
    const bool same_lens = current_ && current_->notes.worn_lens && current_->values.count("wearing") &&
                           current_->values.at("wearing") == values.at("wearing") &&
                           ValueOr(current_->values, "vertex-mm", 12) == ValueOr(values, "vertex-mm", 12);
    s->distance_m = same_lens ? current_->distance_m : DistanceThroughLens(*input_, *lens);
  } else {
    s->distance_m = input_distance_;
  }
  s->values = std::move(values);
  s->focus_pixel = focus_pixel;
  return s;
}

std::shared_ptr<const ViewState> ViewParameters::Apply(const std::string& message) {
  const nlohmann::json j = nlohmann::json::parse(message, nullptr, /*allow_exceptions=*/false);
  Require(!j.is_discarded(), "the message is not JSON");
  Require(j.is_object() && j.size() == 1,
          "a message is one object with one key: {\"set\": {KEY: VALUE}} or {\"focus_at\": [COLUMN, ROW]}");
  std::map<std::string, std::string> values = current_->values;
  std::optional<cv::Point> focus_pixel = current_->focus_pixel;
  if (const auto set = j.find("set"); set != j.end()) {
    Require(set->is_object(), "set: expected an object of KEY: VALUE");
    for (const auto& [key, v] : set->items()) {
      Require(MessageKeys().count(key), "unknown key '" + key + "' (keys: " + KeyList() + ")");
      if (v.is_null() || (IsSwitch(key) && v.is_boolean() && !v.get<bool>()) ||
          (v.is_string() && v.get_ref<const std::string&>().empty()))
        values.erase(key);
      else
        values[key] = FlagText(key, v);
      if (key == "zernike" && values.count(key)) {  // a preset, or the file named on the command line
        const std::vector<std::string>& c = zernike_choices_;
        std::string names;
        for (const std::string& n : c) names += (names.empty() ? "" : ", ") + n;
        Require(std::find(c.begin(), c.end(), values[key]) != c.end(),
                "zernike: '" + values[key] + "' is not one of " + names +
                    " (the presets, and a file given as lgtsim view --zernike FILE)");
      }
      if (key == "focus" || key == "accommodation") focus_pixel.reset();
    }
  } else if (const auto at = j.find("focus_at"); at != j.end()) {
    const cv::Mat& distance = *current_->distance_m;
    Require(at->is_array() && at->size() == 2 && (*at)[0].is_number_integer() && (*at)[1].is_number_integer(),
            "focus_at: expected [COLUMN, ROW], two whole numbers");
    const long long x = (*at)[0].get<long long>(), y = (*at)[1].get<long long>();
    Require(x >= 0 && y >= 0 && x < distance.cols && y < distance.rows,
            "focus_at: pixel (" + std::to_string(x) + ", " + std::to_string(y) + ") lies outside the " +
                std::to_string(distance.cols) + "x" + std::to_string(distance.rows) + " image");
    focus_pixel = cv::Point(static_cast<int>(x), static_cast<int>(y));
    values["focus"] = Text(distance.at<float>(focus_pixel->y, focus_pixel->x));
    values.erase("accommodation");
  } else {
    throw Error("unknown message '" + j.begin().key() + "' (messages: set, focus_at)");
  }
  std::shared_ptr<const ViewState> next = Resolve(std::move(values), focus_pixel);
  std::const_pointer_cast<ViewState>(next)->seq = next_seq_++;
  current_ = next;
  return current_;
}

namespace {

struct JpegError {
  jpeg_error_mgr manager;
  std::jmp_buf jump;
  char message[JMSG_LENGTH_MAX];
};
[[noreturn]] void OnJpegError(j_common_ptr c) {
  JpegError* e = reinterpret_cast<JpegError*>(c->err);
  (*c->err->format_message)(c, e->message);
  std::longjmp(e->jump, 1);
}

// libjpeg(-turbo)'s compressor over 8-bit RGB rows, chroma at full
// resolution (4:4:4: OpenCV's imencode offers only 4:2:0, whose colour loss
// alone costs some 0.01 of SSIM on this scene). Returns false with `error`
// filled if libjpeg fails; only plain data lives across its setjmp.
bool CompressRgb(const cv::Mat& rgb, int quality, unsigned char** bytes, unsigned long* size,
                 JpegError& error) {
  jpeg_compress_struct c;
  c.err = jpeg_std_error(&error.manager);
  error.manager.error_exit = OnJpegError;
  if (setjmp(error.jump)) {
    jpeg_destroy_compress(&c);
    return false;
  }
  jpeg_create_compress(&c);
  jpeg_mem_dest(&c, bytes, size);
  c.image_width = static_cast<JDIMENSION>(rgb.cols);
  c.image_height = static_cast<JDIMENSION>(rgb.rows);
  c.input_components = 3;
  c.in_color_space = JCS_RGB;
  jpeg_set_defaults(&c);
  jpeg_set_quality(&c, quality, TRUE);
  for (int i = 0; i < c.num_components; ++i) c.comp_info[i].h_samp_factor = c.comp_info[i].v_samp_factor = 1;
  jpeg_start_compress(&c, TRUE);
  while (c.next_scanline < c.image_height) {
    JSAMPROW row = const_cast<JSAMPLE*>(rgb.ptr<uchar>(static_cast<int>(c.next_scanline)));
    jpeg_write_scanlines(&c, &row, 1);
  }
  jpeg_finish_compress(&c);
  jpeg_destroy_compress(&c);
  return true;
}

}  // namespace

namespace {
// The JPEG of an 8-bit RGB image.
std::string CompressJpeg(const cv::Mat& rgb, int quality) {
  Require(rgb.type() == CV_8UC3, "a JPEG frame needs a colour image");
  unsigned char* bytes = nullptr;
  unsigned long size = 0;
  JpegError error;
  const bool ok = CompressRgb(rgb, quality, &bytes, &size, error);
  std::string out = ok ? std::string(reinterpret_cast<const char*>(bytes), size) : std::string();
  std::free(bytes);
  Require(ok, std::string("JPEG encoding failed: ") + error.message);
  return out;
}

void RequireQuality(int quality) {
  Require(quality >= 1 && quality <= 100, "JPEG quality must be 1..100, got " + std::to_string(quality));
}
}  // namespace

std::string EncodeJpeg(const cv::Mat& linear_rgb, int quality) {
  RequireQuality(quality);
  return CompressJpeg(EncodeEightBit(linear_rgb), quality);
}

namespace {
// The point at `object_D` seen through the state's eye (and worn lens), as
// `lgtsim psf` renders it with the state's gather, peak-normalised to 8 bits.
std::string PsfPng(const ViewState& s, double object_D, nlohmann::json& info) {
  const double D = s.notes.worn_lens ? RenderDiopters(object_D, *s.notes.worn_lens) : object_D;
  const double f = s.scene->focal_px;
  const int side = std::min(PointSpreadSize(s.eye, D, f), kMaxPsfSide);
  const bool tree = s.settings.model == GatherModel::kTree;
  cv::Mat psf = tree ? RenderPointSpread(s.eye, MakePupilGrid(s.settings.rays), D, f, side)
                     : RenderFootprintPointSpread(s.eye, s.settings.lattice_radius, D, f, side);
  double peak = 0;
  cv::minMaxLoc(psf, nullptr, &peak);
  cv::Mat grey;
  psf.convertTo(grey, CV_8U, peak > 0 ? 255.0 / peak : 0);
  std::vector<uchar> bytes;
  Require(cv::imencode(".png", grey, bytes), "PNG encoding failed");
  const double r = f * s.eye.pupil_mm * 1e-3;
  info = {{"type", "psf"},
          {"distance_m", 1 / object_D},
          {"diopters_seen", D},
          {"size", side},
          {"gather", Name(s.settings.model)},
          {"blur_px", {r * std::abs(D - s.eye.PowerAlongAxis()), r * std::abs(D - s.eye.PowerAcrossAxis())}}};
  return {bytes.begin(), bytes.end()};
}
}  // namespace

RenderedFrame FrameRenderer::Render(std::shared_ptr<const ViewState> s) {
  RenderedFrame out;
  out.start = std::chrono::steady_clock::now();
  if (!held_ || &held_->scene() != s->scene.get()) {
    held_.reset();  // the old scene's plane stack first
    held_.emplace(s->scene);
  }
  bool rendered = false;
  tbb::task_group group(context_);  // the gather's parallel loops run bound to context_
  group.run_and_wait([&] {
    out.image = held_->Render(s->eye, s->notes.worn_lens, s->settings, s->extras);
    rendered = true;
  });
  out.cancelled = context_.is_group_execution_cancelled() || !rendered;
  if (rendered) {
    out.build_ms = held_->last().build_ms;
    out.gather_ms = held_->last().gather_ms;
  }
  out.state = std::move(s);
  return out;
}

FrameEncoder::FrameEncoder(int jpeg_quality) : quality_(jpeg_quality) { RequireQuality(jpeg_quality); }

Frame FrameEncoder::Encode(const RenderedFrame& r) {
  const ViewState& s = *r.state;
  const auto convert_start = std::chrono::steady_clock::now();
  const cv::Mat rgb = EncodeEightBit(r.image);
  const double convert_ms = MsSince(convert_start);
  const auto jpeg_start = std::chrono::steady_clock::now();
  Frame f;
  f.seq = s.seq;
  f.jpeg = CompressJpeg(rgb, quality_);
  const double jpeg_ms = MsSince(jpeg_start);
  if (const auto it = s.values.find("focus"); it != s.values.end()) {
    const double object_D = 1 / ParsedNumber(it->second);
    const std::string model = Name(s.settings.model) + std::to_string(s.settings.rays) + "/" +
                              std::to_string(s.settings.lattice_radius);
    if (!psf_key_ || !(psf_key_->first == s.eye) || psf_key_->second != object_D || psf_model_ != model ||
        s.notes.worn_lens) {
      f.psf_png = PsfPng(s, object_D, f.psf_info);
      psf_key_.emplace(s.eye, object_D);
      psf_model_ = model;
    }
  }
  f.info = {{"type", "frame"},
            {"seq", s.seq},
            {"width", r.image.cols},
            {"height", r.image.rows},
            {"gather", Name(s.settings.model)},
            {"build_ms", r.build_ms},
            {"gather_ms", r.gather_ms},
            {"convert_ms", convert_ms},
            {"jpeg_ms", jpeg_ms},
            {"encode_ms", convert_ms + jpeg_ms},
            {"frame_ms", MsSince(r.start)},
            {"bytes", f.jpeg.size()}};
  return f;
}

Frame FrameMaker::Make(const ViewState& s) {
  return encoder_.Encode(renderer_.Render(std::make_shared<const ViewState>(s)));
}

FrameLoop::FrameLoop(std::function<void(Frame)> deliver, std::function<void(const std::string&)> fail,
                     int jpeg_quality, int max_in_flight, bool pipelined)
    : deliver_(std::move(deliver)),
      fail_(std::move(fail)),
      encoder_(jpeg_quality),
      max_in_flight_(max_in_flight) {
  Require(max_in_flight >= 1, "at least one frame in flight");
  if (pipelined) encode_thread_ = std::thread([this] { EncodeStage(); });
  render_thread_ = std::thread([this] { RenderStage(); });
}

FrameLoop::~FrameLoop() {
  RequestStop();
  render_thread_.join();
  if (encode_thread_.joinable()) encode_thread_.join();
}

void FrameLoop::RequestStop() {
  {
    std::lock_guard lock(mutex_);
    stop_ = true;
  }
  renderer_.Cancel();
  wake_.notify_all();
}

void FrameLoop::Submit(std::shared_ptr<const ViewState> state) {
  {
    std::lock_guard lock(mutex_);
    waiting_ = std::move(state);  // an older waiting state is dropped: the newest wins
  }
  wake_.notify_all();
}

void FrameLoop::Delivered() {
  {
    std::lock_guard lock(mutex_);
    if (in_flight_ > 0) --in_flight_;
  }
  wake_.notify_all();
}

int FrameLoop::frames_made() const {
  std::lock_guard lock(mutex_);
  return made_;
}

void FrameLoop::Failed(const std::string& message) {
  {
    std::lock_guard lock(mutex_);
    --in_flight_;
    if (stop_) return;
  }
  wake_.notify_all();
  fail_(message);
}

// Encodes and delivers (on the calling thread) unless stopped meanwhile.
void FrameLoop::Finish(const RenderedFrame& r) {
  try {
    Frame frame = encoder_.Encode(r);
    {
      std::lock_guard lock(mutex_);
      ++made_;
      if (stop_) return;
    }
    deliver_(std::move(frame));
  } catch (const std::exception& e) {
    Failed(e.what());
  }
}

bool FrameLoop::HandOver(RenderedFrame r) {
  {
    std::unique_lock lock(mutex_);
    wake_.wait(lock, [this] { return stop_ || !rendered_; });  // the encoder has taken the one before
    if (stop_) return false;
    rendered_.emplace(std::move(r));
  }
  wake_.notify_all();
  return true;
}

void FrameLoop::RenderStage() {
  const bool pipelined = encode_thread_.joinable();
  for (;;) {
    std::shared_ptr<const ViewState> state;
    {
      std::unique_lock lock(mutex_);
      wake_.wait(lock, [this] { return stop_ || (waiting_ && in_flight_ < max_in_flight_); });
      if (stop_) return;
      state = std::move(waiting_);
      waiting_.reset();
      ++in_flight_;
    }
    std::optional<RenderedFrame> r;
    try {
      r.emplace(renderer_.Render(std::move(state)));
    } catch (const std::exception& e) {
      Failed(e.what());
      continue;
    }
    if (r->cancelled) return;  // stopping
    if (!pipelined)
      Finish(*r);
    else if (!HandOver(std::move(*r)))
      return;
  }
}

void FrameLoop::EncodeStage() {
  for (;;) {
    std::optional<RenderedFrame> r;
    {
      std::unique_lock lock(mutex_);
      wake_.wait(lock, [this] { return stop_ || rendered_.has_value(); });
      if (stop_) return;
      r.swap(rendered_);
    }
    wake_.notify_all();  // the render stage may hand over the next
    Finish(*r);
  }
}

FrameLoopReaper::FrameLoopReaper() : thread_([this] { Run(); }) {}

FrameLoopReaper::~FrameLoopReaper() {
  {
    std::lock_guard lock(mutex_);
    stop_ = true;
  }
  wake_.notify_all();
  thread_.join();
}

void FrameLoopReaper::Retire(std::unique_ptr<FrameLoop> loop) {
  if (!loop) return;
  loop->RequestStop();
  {
    std::lock_guard lock(mutex_);
    queue_.push_back(std::move(loop));
  }
  wake_.notify_all();
}

void FrameLoopReaper::Drain() {
  std::unique_lock lock(mutex_);
  drained_.wait(lock, [this] { return queue_.empty() && !busy_; });
}

void FrameLoopReaper::Run() {
  for (;;) {
    std::vector<std::unique_ptr<FrameLoop>> batch;
    {
      std::unique_lock lock(mutex_);
      wake_.wait(lock, [this] { return stop_ || !queue_.empty(); });
      if (queue_.empty()) return;  // stopping, and nothing left to end
      batch.swap(queue_);
      busy_ = true;
    }
    batch.clear();  // each destructor waits for its frame in progress
    {
      std::lock_guard lock(mutex_);
      busy_ = false;
    }
    drained_.notify_all();
  }
}

}  // namespace lgtsim::viewer
