#include "app/provenance.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <regex>

#include "app/cli_options.h"
#include "core/error.h"
#include "core/image.h"
#include "core/sha256.h"
#include "core/text_io.h"
#include "core/version.h"
#include "core/worn_lens.h"
#include "core/zernike.h"

namespace lgtsim::cli {

namespace fs = std::filesystem;

namespace {
// Options whose values are input paths: made absolute in "command", so a
// sidecar replays from any folder.
const std::set<std::string> kPathOptions = {"--scene", "--color", "--depth", "--calib", "--zernike"};

std::string UtcNow() {
  const std::time_t t = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

bool IsFlag(const CLI::Option* o) { return o->get_expected_max() == 0; }

// An option's value as JSON: a number where the text is a decimal number
// ("60" -> 60, "0.4" -> 0.4), else the text ("300,200,64,48", "auto").
nlohmann::json ValueJson(const std::string& text) {
  static const std::regex kNumber(R"([-+]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][-+]?[0-9]+)?)");
  if (!std::regex_match(text, kNumber)) return text;
  if (text.find_first_of(".eE") == std::string::npos && text.size() < 16) return std::stoll(text);
  const double v = std::strtod(text.c_str(), nullptr);
  return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(text);
}

nlohmann::json ValuesJson(const std::vector<std::string>& values) {
  if (values.size() == 1) return ValueJson(values[0]);
  nlohmann::json out = nlohmann::json::array();
  for (const std::string& v : values) out.push_back(ValueJson(v));
  return out;
}
}  // namespace

std::string SidecarPath(const std::string& output) { return output + ".json"; }

nlohmann::json CommandJson(const CLI::App& app, const std::string& name,
                           const std::set<std::string>& not_replayed) {
  nlohmann::json command = nlohmann::json::array({name}), parameters = nlohmann::json::object();
  for (const CLI::Option* o : app.get_options()) {
    const std::string flag = o->get_name();
    if (flag == "--help" || flag.rfind("--", 0) != 0 || flag == "--from-sidecar") continue;
    const std::string key = flag.substr(2);
    if (o->count() == 0) {
      const std::string d = o->get_default_str();
      parameters[key] = IsFlag(o)   ? nlohmann::json(false)
                        : d.empty() ? nlohmann::json(nullptr)
                                    : ValueJson(d);
      continue;
    }
    std::vector<std::string> values = o->results();
    if (kPathOptions.count(flag))
      for (std::string& v : values)
        if (!(flag == "--zernike" && ZernikePreset(v)))
          v = fs::absolute(v).lexically_normal().string();  // a preset is a name
    parameters[key] = IsFlag(o) ? nlohmann::json(true) : ValuesJson(values);
    if (not_replayed.count(flag)) continue;
    if (IsFlag(o)) {
      command.push_back(flag);
    } else {
      for (const std::string& v : values) command.push_back(flag), command.push_back(v);
    }
  }
  return {{"command", command}, {"parameters", parameters}};
}

nlohmann::json InputsJson(const std::vector<std::pair<std::string, std::string>>& inputs) {
  nlohmann::json out = nlohmann::json::array();
  for (const auto& [flag, path] : inputs) {
    if (path.empty() || (flag == "--zernike" && ZernikePreset(path))) continue;  // a preset is no file
    std::vector<fs::path> files;
    if (fs::is_directory(path)) {  // a Middlebury folder: the files its loader reads
      for (const char* name : {"calib.txt", "disp0.pfm", "im0.png"})
        if (fs::is_regular_file(fs::path(path) / name)) files.push_back(fs::path(path) / name);
    } else {
      files.push_back(path);
    }
    for (const fs::path& f : files)
      out.push_back({{"flag", flag},
                     {"path", fs::absolute(f).lexically_normal().string()},
                     {"bytes", static_cast<long long>(fs::file_size(f))},
                     {"sha256", Sha256File(f.string())}});
  }
  return out;
}

nlohmann::json EyeJson(const Eye& e, const EyeNotes& n) {
  nlohmann::json j = {{"sphere_D", e.refraction.sphere_D},
                      {"cylinder_D", e.refraction.cylinder_D},
                      {"axis_deg", e.refraction.axis_deg},
                      {"sign", "paper (+ myopia), axis counter-clockwise on screen"},
                      {"pupil_mm", e.pupil_mm},
                      {"accommodation_D", e.accommodation_D},
                      {"warnings", n.warnings}};
  if (n.worn_lens) {
    j["worn_lens"] = {{"prescription", PrescriptionText(*n.worn_lens)}, {"vertex_m", n.worn_lens->vertex_m}};
    j["eye_without_lens"] = {{"sphere_D", n.eye_error.sphere_D},
                             {"cylinder_D", n.eye_error.cylinder_D},
                             {"axis_deg", n.eye_error.axis_deg}};
  }
  if (n.focus)
    j["focus"] = {{"target_D", n.focus->target_D}, {"target_defocus_D", n.focus->target_defocus_D}};
  if (e.higher_order) {
    nlohmann::json c = nlohmann::json::object();
    for (const auto& [index, um] : e.higher_order->zernike().coefficients_um) c[std::to_string(index)] = um;
    j["higher_order"] = {{"pupil_mm", e.higher_order->pupil_mm()},
                         {"frame", "wearer's view (OSA x mirrored)"},
                         {"coefficients_um", c}};
  }
  return j;
}

void AddRelativePaths(nlohmann::json& sidecar, const std::string& sidecar_path) {
  if (!sidecar.contains("inputs")) return;
  const fs::path dir = fs::absolute(sidecar_path).lexically_normal().parent_path();
  for (auto& in : sidecar["inputs"])
    if (in.contains("path")) in["path_from_sidecar"] = fs::path(in["path"]).lexically_relative(dir).string();
}

nlohmann::json Sidecar(nlohmann::json fields) {
  nlohmann::json j = {{"lgtsim_version", Version()}, {"sidecar_format", 1}, {"written_utc", UtcNow()}};
  j.update(fields);
  return j;
}

void WriteImageWithSidecar(const std::string& path, const cv::Mat& image, bool encode_srgb,
                           const nlohmann::json& sidecar, bool write_sidecar) {
  for (PendingFile& p : WriteImageWithSidecarPending(path, image, encode_srgb, sidecar, write_sidecar))
    p.Commit();
}

std::vector<PendingFile> WriteImageWithSidecarPending(const std::string& path, const cv::Mat& image,
                                                      bool encode_srgb, const nlohmann::json& sidecar,
                                                      bool write_sidecar) {
  nlohmann::json full = sidecar;
  full["output"] = fs::path(path).filename().string();
  AddRelativePaths(full, SidecarPath(path));
  ImageMetadata metadata = {{"Software", std::string("lgtsim ") + Version()}};
  // The JSON in EXR, TIFF and PNG headers; not in JPEG's EXIF, where a few KB
  // of text pushes the image data out of the truncation check's reach.
  if (!IsJpegPath(path)) metadata.push_back({"ImageDescription", full.dump()});
  std::vector<PendingFile> files;
  files.push_back(WriteImagePending(path, image, encode_srgb, 95, metadata));
  // Last: a sidecar says its output is complete.
  if (write_sidecar) files.push_back(WriteTextPending(SidecarPath(path), full.dump(2) + "\n"));
  return files;
}

namespace {
// Refuses a replay when an input file changed since the sidecar was written.
void RequireInputsUnchanged(const nlohmann::json& sidecar, const std::string& file) {
  if (!sidecar.contains("inputs")) return;
  for (const auto& in : sidecar["inputs"]) {
    const std::string path = in.value("path", "");
    RequireInput(fs::is_regular_file(path),
                 "--from-sidecar '" + file + "': its input '" + path + "' is gone");
    RequireInput(
        Sha256File(path) == in.value("sha256", ""),
        "--from-sidecar '" + file + "': its input '" + path +
            "' changed since the sidecar was written (SHA-256 differs): the replay would not be the same "
            "render");
  }
}
}  // namespace

std::vector<std::string> ExpandFromSidecar(const std::vector<std::string>& argv) {
  size_t at = 0;
  std::string file;
  for (size_t i = 1; i < argv.size(); ++i) {
    if (argv[i] == "--from-sidecar") {
      Require(i + 1 < argv.size(), "--from-sidecar needs a sidecar JSON file");
      at = i, file = argv[i + 1];
    } else if (argv[i].rfind("--from-sidecar=", 0) == 0) {
      at = i, file = argv[i].substr(15);
    }
  }
  if (at == 0) return argv;
  size_t sub = 1;
  while (sub < argv.size() && !argv[sub].empty() && argv[sub][0] == '-') ++sub;  // top-level flags (-q)
  Require(sub < at, "--from-sidecar follows the command's name: lgtsim render --from-sidecar FILE -o OUT");
  const nlohmann::json j = ReadJsonFile(file);
  RequireInput(j.contains("command") && j["command"].is_array() && !j["command"].empty(),
               "--from-sidecar '" + file + "': not an lgtsim sidecar (no \"command\")");
  const std::vector<std::string> stored = j["command"].get<std::vector<std::string>>();
  Require(stored[0] == argv[sub],
          "--from-sidecar '" + file + "' records a '" + stored[0] + "' command, not '" + argv[sub] + "'");
  RequireInputsUnchanged(j, file);
  // The flags given here replace the sidecar's: drop those from the stored command.
  std::vector<std::string> given(argv.begin() + sub + 1, argv.end());
  given.erase(given.begin() + (at - sub - 1),
              given.begin() + (at - sub - 1) + (argv[at] == "--from-sidecar" ? 2 : 1));
  std::set<std::string> overridden;
  for (const std::string& g : given)
    if (g.rfind("--", 0) == 0) overridden.insert(g.substr(0, g.find('=')));
  std::vector<std::string> out(argv.begin(), argv.begin() + sub + 1);
  bool keep = true;
  for (size_t i = 1; i < stored.size(); ++i) {
    if (stored[i].rfind("--", 0) == 0) keep = !overridden.count(stored[i]);
    if (keep) out.push_back(stored[i]);
  }
  out.insert(out.end(), given.begin(), given.end());
  return out;
}

void AddSidecarOptions(CLI::App* app, std::string& from_sidecar, bool& no_sidecar) {
  // main() expands --from-sidecar before parsing (ExpandFromSidecar); the
  // option is here for --help, and a value left in it means it was misplaced.
  app->add_option("--from-sidecar", from_sidecar,
                  "replay the command recorded in a sidecar JSON (OUT.json of an earlier run; its "
                  "inputs must be unchanged); options given here replace the recorded ones")
      ->type_name("FILE")
      ->group("Output");
  app->add_flag("--no-sidecar", no_sidecar,
                "do not write OUT.json beside the output (parameters, eye, version, timings, input SHA-256)")
      ->group("Output");
}

}  // namespace lgtsim::cli
