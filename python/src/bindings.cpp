// The module's bindings. The eye and the render model arrive as lgtsim.Eye
// and lgtsim.RenderOptions (python/src/options.h: made from the fields of
// view/parameters.h, checked as the CLI checks its flags) and are resolved by
// the CLI's own functions (MakeEye, MakeRenderSettings), so a value means
// exactly what it means on the command line.
#include <nanobind/stl/optional.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>
#include <CLI/CLI.hpp>

#include <memory>

#include "app/batch.h"
#include "app/calibrate_job.h"
#include "app/cli_options.h"
#include "app/lca_render.h"
#include "app/provenance.h"
#include "app/render_job.h"
#include "arrays.h"
#include "bindings.h"
#include "calibration/lens_calibration.h"
#include "core/chromatic_eye.h"
#include "core/error.h"
#include "core/image.h"
#include "core/pupil.h"
#include "core/threads.h"
#include "core/version.h"
#include "core/worn_lens.h"
#include "lgt/diffraction.h"
#include "lgt/layered_convolution.h"
#include "lgt/model_budget.h"
#include "lgt/point_spread.h"
#include "options.h"
#include "validate/chart.h"
#include "validate/metrics.h"

namespace lgtsim::python {

namespace nb = nanobind;
using namespace nb::literals;
using Flags = std::vector<std::string>;

namespace {

// Parses `flags` with the options `add` defines, as the CLI would; a parse
// error becomes lgtsim::Error naming the flag.
template <class Args, class Add>
Args ParseFlags(const Flags& flags, const char* what, Add add) {
  Args args;
  CLI::App app(what);
  add(&app, args);
  std::vector<std::string> reversed(flags.rbegin(), flags.rend());
  try {
    app.parse(reversed);
  } catch (const CLI::ParseError& e) {
    throw Error(std::string(what) + ": " + e.what());
  }
  return args;
}

// `lgtsim trace`'s render options: the render's plane model and budget
// without the gather's (trace refuses gather, lattice, plane_merge, border).
void RequirePlaneModelOnly(const RenderArgs& a) {
  for (const Field<RenderArgs>& f : ModelFields())
    if (f.name == "gather" || f.name == "lattice" || f.name == "plane-merge" || f.name == "border")
      Require(FieldText(f, a) == FieldText(f, RenderArgs{}),
              "trace: " + Keyword(f.name) + " is the gather's; the trace takes planes, rays, mix, crop");
}
cli::TraceModelArgs ParseTraceModel(const Flags& f) {
  return ParseFlags<cli::TraceModelArgs>(f, "trace", cli::AddTraceModelOptions);
}

// The eye, resolved as `lgtsim render` resolves it (MakeEye: accommodation,
// pupil, worn lens), with its notes.
struct ResolvedEye {
  Eye eye;
  cli::EyeNotes notes;
};
ResolvedEye Resolve(const EyeArgs& args) {
  ResolvedEye r;
  r.eye = cli::MakeEye(args, &r.notes);
  return r;
}

}  // namespace

namespace {

// lgtsim.Renderer: a scene and render options held across frames, rendered
// for one eye at a time as `lgtsim render` renders it, through
// view/held_renderer.h's HeldRenderer (lgt/render.h's Renderer: the plane
// stack and pyramid built once, the rays only when the eye changes). Calls on
// one renderer are serialised.
class PersistentRenderer {
 public:
  PersistentRenderer(RgbdScene scene, const RenderArgs& options) : held_(std::move(scene)), model_(options) {}

  FloatArray Render(const EyeArgs& eye_args, bool lca, bool diffraction) {
    cv::Mat image;
    {
      nb::gil_scoped_release release;
      std::lock_guard lock(mutex_);
      last_eye_ = Resolve(eye_args);
      const ResolvedEye& r = *last_eye_;
      const RenderSettings settings =
          cli::MakeRenderSettings(model_, *held_.SceneFor(r.notes.worn_lens), &r.eye);
      image = held_.Render(
          r.eye, r.notes.worn_lens, settings,
          {lca, diffraction, model_.border == "crop", {model_.max_seconds, model_.max_memory_gb}});
    }
    return ToArray(std::move(image));
  }

  nb::dict Stats() const {
    RenderResult last;
    GatherModel model;
    int ray_builds = 0;
    std::optional<ResolvedEye> eye;
    {
      nb::gil_scoped_release unlocked;  // a render in another thread holds the lock: wait without the GIL
      std::lock_guard lock(mutex_);
      last = held_.last();
      model = held_.settings().model;
      ray_builds = held_.ray_builds();
      eye = last_eye_;
    }
    nb::dict d;
    d["gather"] = Name(model);
    d["rays"] = last.ray_count;
    d["planes"] = static_cast<int>(last.plane_diopters.size());
    d["plane_diopters"] = last.plane_diopters;
    d["border_band_px"] = last.border_band_px;
    d["build_ms"] = last.build_ms;
    d["gather_ms"] = last.gather_ms;
    d["ray_builds"] = ray_builds;
    if (eye) d["eye"] = NotesDict(eye->eye, eye->notes);
    return d;
  }
  const RgbdScene& scene() const { return held_.scene(); }

 private:
  HeldRenderer held_;
  RenderArgs model_;
  std::optional<ResolvedEye> last_eye_;
  mutable std::mutex mutex_;
};

}  // namespace

void BindRenderer(nb::module_& m) {
  nb::class_<PersistentRenderer>(m, "_Renderer")
      .def(nb::init<RgbdScene, const RenderArgs&>(), "scene"_a, "options"_a)
      .def("render", &PersistentRenderer::Render, "eye"_a, "lca"_a = false, "diffraction"_a = false)
      .def("stats", &PersistentRenderer::Stats)
      .def_prop_ro("scene", &PersistentRenderer::scene, nb::rv_policy::reference_internal);
}

namespace {

// As `lgtsim trace` (app/cmd_trace.cpp): the tracer over the scene's plane
// stack; `model_flags` are its --reconstruction, --plane-merge, --match-spread.
cv::Mat Trace(const RgbdScene& scene, const EyeArgs& eye_args, const RenderArgs& render_args,
              const Flags& model_flags, int spp, const std::string& sampling, uint64_t seed,
              const std::string& method) {
  Require(spp >= 1, "spp must be >= 1 (samples per pixel), got " + std::to_string(spp));
  TraceSettings settings;
  settings.sampling = cli::ParsePupilSampling(sampling);
  settings.method = cli::ParseTraceMethod(method);
  const cli::TraceModelArgs model = ParseTraceModel(model_flags);
  settings.reconstruction = cli::ParseTraceModel(model);
  RequirePlaneModelOnly(render_args);
  const ResolvedEye r = Resolve(eye_args);
  const RgbdScene s = cli::SceneForEye(scene, r.notes);
  const RenderSettings render = cli::MakeRenderSettings(render_args, s, &r.eye);
  cli::CopyPlaneModel(render, settings);
  settings.spp = spp;
  settings.seed = seed;
  PlaneStackTracer tracer(s, settings.planes);
  cli::SetTraceModel(model, r.eye, tracer.planes(), s.focal_px, settings);
  return tracer.Trace(r.eye, settings);
}

// The layered-convolution baseline (lgt/layered_convolution.h), as `lgtsim
// bench` runs it: the render's planes, and `rays` pupil rays for its kernels
// (0: the tree's --rays auto count, at most 20,000).
cv::Mat Layered(const RgbdScene& scene, const EyeArgs& eye_args, const RenderArgs& render_args, int rays) {
  Require(rays >= 0 && rays <= kMaxPupilRays, "rays must be 0 (auto) to " + std::to_string(kMaxPupilRays));
  RequirePlaneModelOnly(render_args);
  const ResolvedEye r = Resolve(eye_args);
  const RgbdScene s = cli::SceneForEye(scene, r.notes);
  const RenderSettings render = cli::MakeRenderSettings(render_args, s, &r.eye);
  if (rays == 0) rays = std::min(ChooseModel(s.depth_m, r.eye, s.focal_px).rays, 20000);
  return RenderLayered(s.color, MakePlaneStack(s, render.planes), r.eye, MakePupilGrid(rays), s.focal_px);
}

// As `lgtsim psf` (app/cmd_psf.cpp) without --lca: the image of a point at
// `diopters` (seen through the worn lens when there is one).
cv::Mat PointSpread(const EyeArgs& eye_args, double diopters, double focal_px, int size,
                    const std::string& gather, int rays, int lattice) {
  Require(std::isfinite(diopters) && diopters > 0, "diopters must be > 0");
  Require(std::isfinite(focal_px) && focal_px > 0, "focal_px must be > 0");
  Require(gather == "tree" || gather == "footprint",
          "gather must be 'footprint' or 'tree', got '" + gather + "'");
  Require(lattice >= 0 && lattice <= 64, "lattice must be 0 (auto) to 64 cells");
  const ResolvedEye r = Resolve(eye_args);
  const double D = r.notes.worn_lens ? RenderDiopters(diopters, *r.notes.worn_lens) : diopters;
  if (gather == "tree") return RenderPointSpread(r.eye, MakePupilGrid(rays), D, focal_px, size);
  return RenderFootprintPointSpread(r.eye, lattice, D, focal_px, size);
}

// As `lgtsim compare`: both images encoded to 8-bit sRGB as files hold them.
nlohmann::json CompareImages(const ColorArray& a, const ColorArray& b) {
  const cv::Mat va = ColorView(a, "a"), vb = ColorView(b, "b");
  // Encoding maps NaN and infinity to 0: an image of NaN would compare equal to black.
  Require(cv::checkRange(va) && cv::checkRange(vb), "compare: an image holds NaN or infinite values");
  const cv::Mat ea = EncodeEightBit(va), eb = EncodeEightBit(vb);
  Require(ea.size() == eb.size(), "cannot compare images of different sizes");
  return ComparisonJson(Compare(ea, eb));
}

// `lgtsim batch`'s jobs, one process's scene cache shared by its calls.
std::vector<std::pair<std::string, Flags>> Jobs(const std::vector<cli::BatchJob>& jobs) {
  std::vector<std::pair<std::string, Flags>> out;
  for (const cli::BatchJob& j : jobs) out.emplace_back(j.name, j.args);
  return out;
}
nb::dict RunJob(const std::string& name, const Flags& args) {
  static std::mutex mutex;
  static cli::SceneCache cache;
  cli::BatchJobResult r;
  {
    nb::gil_scoped_release unlocked;
    std::lock_guard lock(mutex);
    r = cli::RunBatchJob({name, args}, cache);
  }
  nb::dict d;
  d["name"] = r.name;
  d["output"] = r.output;
  d["status"] = cli::Name(r.status);
  d["message"] = r.message;
  d["ms"] = r.ms;
  return d;
}

}  // namespace

void BindFunctions(nb::module_& m) {
  const auto release = nb::call_guard<nb::gil_scoped_release>();
  m.def(
      "_trace",
      [](const RgbdScene& s, const EyeArgs& eye, const RenderArgs& render, const Flags& model, int spp,
         const std::string& sampling, uint64_t seed, const std::string& method) {
        cv::Mat image;
        {
          nb::gil_scoped_release unlocked;
          image = Trace(s, eye, render, model, spp, sampling, seed, method);
        }
        return ToArray(std::move(image));
      },
      "scene"_a, "eye"_a, "options"_a, "model_flags"_a, "spp"_a, "sampling"_a, "seed"_a, "method"_a);
  m.def(
      "_layered",
      [](const RgbdScene& s, const EyeArgs& eye, const RenderArgs& render, int rays) {
        cv::Mat image;
        {
          nb::gil_scoped_release unlocked;
          image = Layered(s, eye, render, rays);
        }
        return ToArray(std::move(image));
      },
      "scene"_a, "eye"_a, "options"_a, "rays"_a);
  m.def(
      "_psf",
      [](const EyeArgs& eye, double diopters, double focal_px, int size, const std::string& gather, int rays,
         int lattice) { return ToArray(PointSpread(eye, diopters, focal_px, size, gather, rays, lattice)); },
      "eye"_a, "diopters"_a, "focal_px"_a, "size"_a, "gather"_a, "rays"_a, "lattice"_a);
  m.def(
      "_compare",
      [](const ColorArray& a, const ColorArray& b) {
        nlohmann::json j;
        {
          nb::gil_scoped_release unlocked;
          j = CompareImages(a, b);
        }
        return ToPython(j);
      },
      "a"_a, "b"_a,
      "SSIM and PSNR of two linear images after 8-bit sRGB encoding, as ``lgtsim compare --json``: a dict.");
  m.def(
      "read_image", [](const std::string& path) { return ToArray(ReadColor(path)); }, "path"_a,
      "Reads a colour image as linear RGB float32 (H, W, 3): 8/16-bit files are sRGB-decoded.");
  m.def(
      "read_raw", [](const std::string& path) { return ToArray(ReadRaw(path)); }, "path"_a,
      "Reads a 1- or 3-channel image as float32, values unchanged (integers scaled to [0, 1]).");
  m.def(
      "_write_image",
      [](const std::string& path, nb::ndarray<const float, nb::c_contig, nb::device::cpu> a, bool encode_srgb,
         const std::string& metadata_json, bool sidecar) {
        Require(a.ndim() == 2 || (a.ndim() == 3 && (a.shape(2) == 3 || a.shape(2) == 1)),
                "write_image: expected (H, W) or (H, W, 3) float32");
        const int type = a.ndim() == 2 || a.shape(2) == 1 ? CV_32FC1 : CV_32FC3;
        const cv::Mat view(static_cast<int>(a.shape(0)), static_cast<int>(a.shape(1)), type,
                           const_cast<float*>(a.data()));
        nlohmann::json fields = {{"written_by", "lgtsim.write_image (Python)"}, {"encode_srgb", encode_srgb}};
        if (!metadata_json.empty()) fields["metadata"] = nlohmann::json::parse(metadata_json);
        const nlohmann::json side = cli::Sidecar(fields);
        nb::gil_scoped_release unlocked;
        cli::WriteImageWithSidecar(path, view, encode_srgb, side, sidecar);
      },
      "path"_a, "image"_a, "encode_srgb"_a, "metadata_json"_a, "sidecar"_a);
  m.def(
      "set_threads",
      [](int n) {
        Require(n >= 0 && n <= kMaxThreads,
                "threads must be 0 (all cores) to 1024, got " + std::to_string(n));
        SetThreadCount(n);
      },
      "n"_a,
      "Limits lgtsim's worker threads to n (0: all cores): TBB's, OpenCV's and OpenImageIO's pools. Results "
      "do not depend on it.");
  m.def(
      "_read_manifest", [](const std::string& path) { return Jobs(cli::ReadManifest(path)); }, "path"_a);
  m.def(
      "_parse_manifest",
      [](const std::string& text, const std::string& base_dir) {
        nlohmann::json j;
        try {
          j = nlohmann::json::parse(text);
        } catch (const nlohmann::json::exception& e) {
          throw Error(std::string("batch manifest: not JSON: ") + e.what());
        }
        return Jobs(cli::ParseManifest(j, base_dir));
      },
      "text"_a, "base_dir"_a);
  m.def("_run_batch_job", &RunJob, "name"_a, "args"_a);
  m.def(
      "_calibrate",
      [](const Flags& flags) {  // as `lgtsim calibrate` (app/calibrate_job.h): its --json as a dict
        const cli::CalibrateArgs args =
            ParseFlags<cli::CalibrateArgs>(flags, "calibrate", cli::AddCalibrateOptions);
        nlohmann::json j;
        {
          nb::gil_scoped_release unlocked;
          j = cli::CalibrationJson(args, cli::RunCalibration(args));
        }
        return ToPython(j);
      },
      "flags"_a);
  m.attr("__version__") = Version();
}

}  // namespace lgtsim::python
