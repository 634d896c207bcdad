#include "app/render_job.h"

#include <chrono>

#include "app/lca_render.h"
#include "app/messages.h"
#include "app/provenance.h"
#include "core/error.h"
#include "core/image.h"
#include "core/planes.h"
#include "core/sha256.h"
#include "core/timer.h"
#include "lgt/diffraction.h"
#include "view/cost_budget.h"

namespace lgtsim::cli {

namespace {

// The scene options as one string: the cache's key.
std::string SceneKey(const SceneArgs& a) {
  nlohmann::json j = {a.scene_dir,     a.color_path,  a.depth_path, a.invalid_depth,
                      a.depth_kind,    a.depth_units, a.calib_path, a.depth_scale_shift,
                      a.depth_anchors, a.depth_scale, a.upscale};
  for (const std::optional<double>& v : {a.baseline_mm, a.doffs_px, a.flat_distance_m, a.focal_px, a.hfov_deg,
                                         a.view_distance_m, a.pixel_pitch_mm, a.pixels_per_degree})
    j.push_back(v ? nlohmann::json(*v) : nlohmann::json(nullptr));
  return j.dump();
}

}  // namespace

void AddRenderedViewOptions(CLI::App* sub, SceneArgs& scene, EyeArgs& eye, RenderArgs& model, bool& lca,
                            bool& diffraction) {
  AddSceneOptions(sub, scene);
  AddEyeOptions(sub, eye);
  AddRenderOptions(sub, model);
  AddGatherOptions(sub, model);
  AddLcaOption(sub, lca);
  AddDiffractionOption(sub, diffraction);
}

void AddRenderJobOptions(CLI::App* sub, RenderJob& job) {
  AddRenderedViewOptions(sub, job.scene, job.eye, job.model, job.lca, job.diffraction);
  sub->add_option(
         "-o,--output", job.output,
         "output image (.png, .jpg: 8-bit sRGB; .exr, .tif, .pfm: linear float; .npy: float32 (H, W, 3) "
         "linear RGB for numpy.load)")
      ->required()
      ->group("Output");
  sub->add_option("--save-planes", job.save_planes, "also write the plane-index map in Table 1's colours")
      ->group("Output");
  AddSidecarOptions(sub, job.from_sidecar, job.no_sidecar);
}

std::vector<std::pair<std::string, std::string>> RenderInputs(const RenderJob& j) {
  return {{"--scene", j.scene.scene_dir},
          {"--color", j.scene.color_path},
          {"--depth", j.scene.depth_path},
          {"--calib", j.scene.calib_path},
          {"--zernike", j.eye.zernike}};
}

void CheckRenderOutputs(const RenderJob& job) {
  Require(job.from_sidecar.empty(),
          "--from-sidecar follows the command's name: lgtsim render --from-sidecar FILE -o OUT");
  RequireWritableImagePath(job.output);
  if (!job.save_planes.empty()) RequireWritableImagePath(job.save_planes);
  std::vector<std::pair<std::string, std::string>> outputs = {{"--output", job.output},
                                                              {"--save-planes", job.save_planes}};
  if (!job.no_sidecar) outputs.push_back({"the sidecar of --output", SidecarPath(job.output)});
  RequireDistinctFiles(outputs, RenderInputs(job));
}

std::shared_ptr<const RgbdScene> SceneCache::Get(const SceneArgs& args, double* load_ms, SceneNotes* notes) {
  const std::string key = SceneKey(args);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (auto it = scenes_.find(key); it != scenes_.end()) {
      ++hits_;
      if (load_ms) *load_ms = 0;
      if (notes) *notes = it->second.second;
      return it->second.first;
    }
  }
  const auto start = std::chrono::steady_clock::now();
  SceneNotes loaded;
  auto scene = std::make_shared<const RgbdScene>(LoadScene(args, &loaded));
  if (load_ms) *load_ms = MsSince(start);
  std::lock_guard<std::mutex> lock(mutex_);
  ++loads_;
  const auto& entry = scenes_.emplace(key, std::make_pair(scene, loaded)).first->second;
  if (notes) *notes = entry.second;
  return entry.first;
}

RenderOutcome RunRender(const RenderJob& job, SceneCache& cache) {
  RenderOutcome o;
  o.eye = MakeEye(job.eye, &o.notes);
  HeldRenderer held(cache.Get(job.scene, &o.load_ms, &o.scene_notes), /*keep_tree=*/true);
  const auto start = std::chrono::steady_clock::now();
  const std::shared_ptr<const RgbdScene> s = held.SceneFor(o.notes.worn_lens);
  o.settings = MakeRenderSettings(job.model, *s, &o.eye);  // refuses a render beyond the budget
  if (job.lca) Info("%s", LcaMessage().c_str());
  o.image = held.Render(o.eye, o.notes.worn_lens, o.settings,
                        {job.lca,
                         job.diffraction,
                         job.model.border == "crop",
                         {job.model.max_seconds, job.model.max_memory_gb}});
  if (job.diffraction) {  // each channel at its primary's wavelength (core/chromatic_eye.h)
    const std::array<double, 3> nm = ChannelWavelengthsNm();
    Info("lgtsim: --diffraction: Airy first zero %.3f/%.3f/%.3f px (R/G/B)\n",
         AiryFirstZeroPx(o.eye.pupil_mm, nm[0], s->focal_px),
         AiryFirstZeroPx(o.eye.pupil_mm, nm[1], s->focal_px),
         AiryFirstZeroPx(o.eye.pupil_mm, nm[2], s->focal_px));
  }
  o.result = held.last();
  o.render_ms = MsSince(start);
  o.scene_size = s->color.size();
  o.focal_px = s->focal_px;
  o.filled_pixels = s->filled_pixels;
  return o;
}

void WriteRenderOutputs(const RenderJob& job, const RenderOutcome& o, const nlohmann::json& command) {
  const RenderResult& r = o.result;
  nlohmann::json fields = command;
  fields["eye"] = EyeJson(o.eye, o.notes);
  fields["scene"] = {{"width", o.scene_size.width},
                     {"height", o.scene_size.height},
                     {"focal_px", o.focal_px},
                     {"filled_depth_pixels", o.filled_pixels}};
  if (const auto& fit =
          o.scene_notes.inverse_scale_shift)  // 1/Z[m] = scale * value + shift, through the anchors
    fields["scene"]["inverse_depth_fit"] = {{"scale", fit->first}, {"shift", fit->second}};
  if (!o.scene_notes.warnings.empty()) fields["scene"]["warnings"] = o.scene_notes.warnings;
  fields["model"] = {{"gather", Name(o.settings.model)},
                     {"rays", r.ray_count},
                     {"planes", r.plane_diopters.size()},
                     {"plane_diopters", r.plane_diopters},
                     {"border_band_px", r.border_band_px}};
  fields["inputs"] = InputsJson(RenderInputs(job));
  fields["timings_ms"] = {
      {"scene_load", o.load_ms}, {"render", o.render_ms}, {"build", r.build_ms}, {"gather", r.gather_ms}};
  const nlohmann::json sidecar = Sidecar(fields);
  // Every file written before any is put in place: a failed write leaves none.
  std::vector<PendingFile> files;
  if (!job.save_planes.empty()) {
    const cv::Mat colored = ColorizePlaneIndex(r.plane_index, static_cast<int>(r.plane_diopters.size()));
    files = WriteImageWithSidecarPending(
        job.save_planes, o.settings.window.empty() ? colored : colored(o.settings.window).clone(), true,
        sidecar,
        /*write_sidecar=*/false);
  }
  for (PendingFile& p : WriteImageWithSidecarPending(job.output, o.image, true, sidecar, !job.no_sidecar))
    files.push_back(std::move(p));
  for (PendingFile& p : files) p.Commit();
  if (job.no_sidecar) return;
  // The output's own hash, for a batch to check what it keeps (the image's
  // embedded copy cannot hold it); a failure here leaves a sidecar without
  // it, which a batch renders again.
  try {
    nlohmann::json written = ReadJsonFile(SidecarPath(job.output));
    written["output_sha256"] = Sha256File(job.output);
    WriteTextFile(SidecarPath(job.output), written.dump(2) + "\n");
  } catch (const std::exception& e) {  // the output and its sidecar are whole: the run succeeded
    Info("lgtsim: warning: the sidecar of '%s' holds no output_sha256 (%s): a batch will render it again\n",
         job.output.c_str(), e.what());
  }
}

}  // namespace lgtsim::cli
