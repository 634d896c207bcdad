#include "app/batch.h"

#include <sys/stat.h>

#include <chrono>
#include <filesystem>
#include <set>

#include "app/provenance.h"
#include "core/error.h"
#include "core/sha256.h"
#include "core/text_io.h"
#include "core/timer.h"
#include "core/version.h"
#include "core/zernike.h"

namespace lgtsim::cli {

namespace fs = std::filesystem;

namespace {

// Render options whose values are paths, resolved against the manifest's folder.
const std::set<std::string> kPathKeys = {"scene", "color", "depth", "calib", "zernike", "save-planes"};

std::string Resolve(const fs::path& base, const std::string& path) {
  return fs::path(path).is_absolute() ? path : (base / path).lexically_normal().string();
}

// One option value as command-line text.
std::string ValueText(const nlohmann::json& v, const std::string& where) {
  if (v.is_string()) return v.get<std::string>();
  if (v.is_number_integer()) return std::to_string(v.get<long long>());
  if (v.is_number()) return v.dump();  // shortest text that reads back to the same double
  throw Error(where + ": a value must be a string, a number, true/false or an array of those, got " +
              v.dump());
}

// Options (an object) merged into `merged`: a later source's value replaces an earlier one's.
void AppendOptions(const nlohmann::json& options, const std::string& where, nlohmann::json& merged) {
  Require(options.is_object(), where + " must be an object of render options, got " + options.dump());
  for (const auto& [key, value] : options.items()) {
    Require(key != "output" && key != "o",
            where + ": the output is given by the manifest's \"output\" or a job's");
    merged[key] = value;
  }
}

std::vector<std::string> ArgsOf(const nlohmann::json& merged, const fs::path& base,
                                const std::string& where) {
  std::vector<std::string> args;
  for (const auto& [key, value] : merged.items()) {
    const std::string flag = "--" + key, at = where + ", option \"" + key + "\"";
    if (value.is_null() || (value.is_boolean() && !value.get<bool>())) continue;
    if (value.is_boolean()) {
      args.push_back(flag);
      continue;
    }
    const nlohmann::json values = value.is_array() ? value : nlohmann::json::array({value});
    for (const auto& v : values) {
      std::string text = ValueText(v, at);
      if (kPathKeys.count(key) && !(key == "zernike" && ZernikePreset(text)))
        text = Resolve(base, text);  // a preset is a name
      args.push_back(flag);
      args.push_back(text);
    }
  }
  return args;
}

const nlohmann::json& Named(const nlohmann::json& manifest, const char* table, const nlohmann::json& key,
                            const std::string& where) {
  Require(key.is_string(), where + ": \"" + std::string(table).substr(0, std::string(table).size() - 1) +
                               "\" must name an entry of \"" + table + "\"");
  Require(manifest.contains(table) && manifest[table].contains(key.get<std::string>()),
          where + ": no " + std::string(table).substr(0, std::string(table).size() - 1) + " '" +
              key.get<std::string>() + "' in the manifest's \"" + table + "\"");
  return manifest[table][key.get<std::string>()];
}

std::string Expand(std::string pattern, const std::string& scene, const std::string& eye) {
  for (const auto& [token, value] : {std::pair<std::string, std::string>{"{scene}", scene}, {"{eye}", eye}})
    for (size_t at; (at = pattern.find(token)) != std::string::npos;)
      pattern.replace(at, token.size(), value);
  return pattern;
}

}  // namespace

std::vector<BatchJob> ParseManifest(const nlohmann::json& m, const std::string& base_dir) {
  Require(m.is_object(), "a batch manifest is a JSON object (scenes, eyes, output, jobs)");
  for (const auto& [key, value] : m.items())
    Require(
        key == "output_dir" || key == "defaults" || key == "scenes" || key == "eyes" || key == "output" ||
            key == "jobs",
        "manifest: unknown key \"" + key + "\" (known: output_dir, defaults, scenes, eyes, output, jobs)");
  const fs::path base = base_dir.empty() ? fs::path(".") : fs::path(base_dir);
  const fs::path out_dir =
      m.contains("output_dir") ? fs::path(Resolve(base, m["output_dir"].get<std::string>())) : base;
  const nlohmann::json defaults = m.value("defaults", nlohmann::json::object());
  // (name, scene, eye, own options, output)
  struct Spec {
    std::string name;
    nlohmann::json scene, eye, options;
    std::string output;
  };
  std::vector<Spec> specs;
  if (m.contains("jobs")) {
    Require(m["jobs"].is_array() && !m["jobs"].empty(), "manifest: \"jobs\" must be a non-empty array");
    int i = 0;
    for (const auto& j : m["jobs"]) {
      const std::string where = "manifest: job " + std::to_string(++i);
      Require(j.is_object(), where + " must be an object");
      Spec s;
      s.scene = j.contains("scene") ? Named(m, "scenes", j["scene"], where) : nlohmann::json::object();
      s.eye = j.contains("eye") ? Named(m, "eyes", j["eye"], where) : nlohmann::json::object();
      s.options = j.value("options", nlohmann::json::object());
      const std::string scene = j.value("scene", "scene"), eye = j.value("eye", "eye");
      s.name = j.value("name", scene + "_" + eye);
      Require(j.contains("output") || m.contains("output"), where + " has no \"output\" (nor the manifest)");
      s.output = Expand(
          j.contains("output") ? j["output"].get<std::string>() : m["output"].get<std::string>(), scene, eye);
      specs.push_back(s);
    }
  } else {
    Require(m.contains("scenes") && m["scenes"].is_object() && !m["scenes"].empty() && m.contains("eyes") &&
                m["eyes"].is_object() && !m["eyes"].empty(),
            "manifest: give \"scenes\" and \"eyes\" (every pair is a job), or \"jobs\"");
    const std::string pattern = m.value("output", "{scene}_{eye}.png");
    for (const auto& [scene, sv] : m["scenes"].items())
      for (const auto& [eye, ev] : m["eyes"].items())
        specs.push_back({scene + "_" + eye, sv, ev, nlohmann::json::object(), Expand(pattern, scene, eye)});
  }
  std::vector<BatchJob> jobs;
  std::set<std::string> outputs, names;
  std::set<std::pair<dev_t, ino_t>> identities;
  for (const Spec& s : specs) {
    const std::string where = "manifest: job '" + s.name + "'";
    nlohmann::json merged = nlohmann::json::object();
    AppendOptions(defaults, "manifest: \"defaults\"", merged);
    AppendOptions(s.scene, where + ": its scene", merged);
    AppendOptions(s.eye, where + ": its eye", merged);
    AppendOptions(s.options, where + ": its options", merged);
    BatchJob job{s.name, ArgsOf(merged, base, where)};
    const std::string output = Resolve(out_dir, s.output);
    // The same file by any path: symbolic links resolved, and an existing
    // file by its device and inode (a hard link).
    std::error_code ec;
    const fs::path canonical = fs::weakly_canonical(fs::absolute(output), ec);
    struct stat st {};
    const bool exists = ::stat(output.c_str(), &st) == 0;
    Require(
        outputs.insert(ec ? fs::absolute(output).lexically_normal().string() : canonical.string()).second &&
            (!exists || identities.insert({st.st_dev, st.st_ino}).second),
        where + " writes '" + output + "', the same file as another job's output");
    Require(names.insert(s.name).second, where + ": two jobs have this name");
    job.args.insert(job.args.end(), {"--output", output});
    jobs.push_back(std::move(job));
  }
  return jobs;
}

std::vector<BatchJob> ReadManifest(const std::string& path) {
  return AsInputError(
      [&] { return ParseManifest(ReadJsonFile(path), fs::path(path).parent_path().string()); });
}

const char* Name(BatchJobResult::Status s) {
  switch (s) {
    case BatchJobResult::Status::kDone: return "done";
    case BatchJobResult::Status::kSkipped: return "skipped";
    case BatchJobResult::Status::kFailed: return "failed";
  }
  return "?";
}

namespace {
// Why an existing output cannot be kept for a job (empty: it can): kept only
// when its sidecar records this job's parameters and lgtsim version, every
// input is the file it hashed, and the output is the file it hashed
// (WriteRenderOutputs' output_sha256). Anything else is rendered again.
std::string WhyNotKept(const std::string& output, const nlohmann::json& command) {
  const std::string side = SidecarPath(output);
  if (!fs::exists(output) || !fs::exists(side)) return "not written";
  nlohmann::json j;
  try {
    j = ReadJsonFile(side);
  } catch (const std::exception&) {
    return "its sidecar is unreadable";
  }
  if (j.value("lgtsim_version", "") != Version()) return "written by another lgtsim version";
  if (!j.contains("parameters") || j["parameters"] != command["parameters"])
    return "its sidecar records other parameters";
  for (const auto& in : j.value("inputs", nlohmann::json::array())) {
    const std::string path = in.value("path", "");
    if (!fs::is_regular_file(path) || Sha256File(path) != in.value("sha256", ""))
      return "its input '" + path + "' changed";
  }
  if (!j.contains("output_sha256") || Sha256File(output) != j["output_sha256"].get<std::string>())
    return "the output is not the file its sidecar describes";
  return {};
}
}  // namespace

BatchJobResult RunBatchJob(const BatchJob& job, SceneCache& cache) {
  const auto start = std::chrono::steady_clock::now();
  BatchJobResult r;
  r.name = job.name;
  try {
    RenderJob rj;
    CLI::App app{"render"};
    AddRenderJobOptions(&app, rj);
    std::vector<std::string> reversed(job.args.rbegin(), job.args.rend());  // CLI11 takes them reversed
    app.parse(reversed);
    r.output = rj.output;
    Require(!rj.no_sidecar, "no-sidecar: a batch resumes by the sidecars, so every job writes one");
    nlohmann::json command = CommandJson(app, "render", {"--output", "--save-planes", "--from-sidecar"});
    command["batch_job"] = job.name;
    const std::string stale = WhyNotKept(rj.output, command);
    if (stale.empty()) {
      r.status = BatchJobResult::Status::kSkipped;
    } else {
      if (stale != "not written") r.message = "rendered again: " + stale;
      const fs::path folder = fs::path(rj.output).parent_path();
      std::error_code ec;
      if (!folder.empty()) fs::create_directories(folder, ec);  // the manifest's output folders
      Require(!ec, "cannot create the folder '" + folder.string() + "': " + ec.message());
      CheckRenderOutputs(rj);
      const RenderOutcome o = RunRender(rj, cache);
      WriteRenderOutputs(rj, o, command);
      r.status = BatchJobResult::Status::kDone;
    }
  } catch (const CLI::ParseError& e) {
    r.message = e.what();
  } catch (const std::bad_alloc&) {
    r.message = "out of memory";
  } catch (const std::exception& e) {
    r.message = e.what();
  }
  r.ms = MsSince(start);
  return r;
}

}  // namespace lgtsim::cli
