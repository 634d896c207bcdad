// lgtsim table2: the paper's Table 2 against modelled lens captures (or the
// user's photographs), with sweeps that show where the agreement breaks.
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <memory>

#include "app/capture_options.h"
#include "app/cli_options.h"
#include "app/commands.h"
#include "core/error.h"
#include "core/image.h"
#include "core/text_io.h"
#include "experiments/table2.h"

namespace lgtsim::cli {

namespace {

namespace fs = std::filesystem;

// The first of DIR/rowN/NAME.{jpg,jpeg,png,tif,tiff} that exists, or "".
std::string FindPhoto(const fs::path& dir, const std::string& name) {
  for (const char* ext : {".jpg", ".jpeg", ".png", ".JPG", ".tif", ".tiff"})
    if (fs::is_regular_file(dir / (name + ext))) return (dir / (name + ext)).string();
  return "";
}

void WriteBytes(const std::string& path, const std::vector<uchar>& bytes) {
  WriteTextFile(path, std::string(bytes.begin(), bytes.end()));
}

struct Table2Command {
  std::string out_dir, photos_dir, layout_path, reference, capture, corrections_dir;
  std::vector<int> rows;
  bool sweeps = false, save_images = true, calibrate = true;
  int threads = 0;
  Table2Options o;

  void Run() {
    const ThreadLimit limit(threads);
    Require(!out_dir.empty(), "--out DIR is required");
    Require(!fs::exists(out_dir) || fs::is_directory(out_dir), "--out '" + out_dir + "' is not a folder");
    for (size_t i = 0; i < rows.size(); ++i)
      for (size_t j = 0; j < i; ++j)
        Require(rows[i] != rows[j], "--row " + std::to_string(rows[i]) + " is given twice");
    o.rows = rows;
    Require(reference.empty() == capture.empty(), "give both --reference and --capture, or neither");
    if (!reference.empty()) {
      Require(rows.size() == 1, "--reference/--capture are one row's photographs: choose it with --row N");
      o.photos[rows[0]] = {reference, capture};
    }
    if (!photos_dir.empty()) {
      RequireInput(fs::is_directory(photos_dir), "--photos '" + photos_dir + "' is not a folder");
      for (int r = 1; r <= 5; ++r) {
        const fs::path d = fs::path(photos_dir) / ("row" + std::to_string(r));
        const std::string ref = FindPhoto(d, "reference"), cap = FindPhoto(d, "capture");
        if (ref.empty() && cap.empty()) continue;
        if (!rows.empty() && std::find(rows.begin(), rows.end(), r) == rows.end()) continue;  // not asked for
        Require(!ref.empty() && !cap.empty(), "'" + d.string() + "' needs both reference.* and capture.*");
        o.photos[r] = {ref, cap};
      }
      Require(!o.photos.empty(), "--photos '" + photos_dir + "' has no rowN/reference.* + rowN/capture.*");
      if (layout_path.empty() && fs::is_regular_file(fs::path(photos_dir) / "layout.json"))
        layout_path = (fs::path(photos_dir) / "layout.json").string();
    }
    if (!layout_path.empty()) o.photo_layout = ReadChartLayout(layout_path);
    if (!corrections_dir.empty()) {
      RequireInput(fs::is_directory(corrections_dir),
                   "--corrections '" + corrections_dir + "' is not a folder");
      for (int r = 1; r <= 5; ++r) {
        const fs::path f = fs::path(corrections_dir) / ("row" + std::to_string(r) + ".json");
        if (fs::is_regular_file(f))
          o.corrections[r] = AsInputError([&] { return CorrectionsFromJson(ReadJsonFile(f.string())); });
      }
    }
    // The calibration fits each row's corrections (rows with --corrections files keep those).
    o.calibrate = calibrate;
    Require(
        o.photos.empty() || o.photo_layout.has_value(),
        "photographs need a chart layout in their pixels (--layout) for the white patches and focal length");
    // Everything is computed before anything is written.
    std::vector<Table2Row> table;
    try {
      table = RunTable2(o);
    } catch (const RowCalibrationError& e) {  // the library's value, the command's flag
      throw Error(std::string(e.what()) + " (table2 --no-calibrate uses the nominal corrections)");
    }
    for (const Table2Row& r : table)
      if (r.fit)
        for (const std::string& w : r.fit->warnings)
          std::fprintf(stderr, "lgtsim: warning: row %d calibration: %s\n", r.paper.row, w.c_str());
    const std::string sweep_csv = sweeps ? Table2Sweeps(o) : "";
    fs::create_directories(out_dir);
    const fs::path dir(out_dir);
    if (save_images) {
      for (const Table2Row& r : table) {
        const std::string p = "row" + std::to_string(r.paper.row) + "_";
        if (!r.capture_jpeg.empty()) {
          WriteBytes((dir / (p + "capture.jpg")).string(), r.capture_jpeg);
          WriteBytes((dir / (p + "reference.jpg")).string(), r.reference_jpeg);
          WriteTextFile((dir / (p + "truth.json")).string(), r.truth.dump(2) + "\n");
        }
        WriteImage((dir / (p + "sim_ca.png")).string(), DecodeEightBit(r.simulation.ca));
        WriteImage((dir / (p + "sim_nca.png")).string(), DecodeEightBit(r.simulation.nca));
        nlohmann::json j = {{"row", r.paper.row},
                            {"source", r.source},
                            {"rays", r.simulation.rays},
                            {"corrections", CorrectionsToJson(r.corrections)},
                            {"ca", ComparisonJson(r.ca)},
                            {"nca", ComparisonJson(r.nca)},
                            {"corrections_kind", r.corrections_kind},
                            {"nominal_corrections", CorrectionsToJson(r.nominal)},
                            {"ca_nominal", ComparisonJson(r.ca_nominal)},
                            {"nca_nominal", ComparisonJson(r.nca_nominal)}};
        if (r.fit) j["calibration"] = calibration::ToJson(*r.fit);
        WriteTextFile((dir / (p + "result.json")).string(), j.dump(2) + "\n");
      }
    }
    if (sweeps) WriteTextFile((dir / "sweeps.csv").string(), sweep_csv);
    WriteTextFile((dir / "table2.csv").string(), Table2Csv(table));
    WriteTextFile((dir / "table2.md").string(), Table2Markdown(table, o));
    std::printf("%s", Table2Csv(table).c_str());
  }
};

}  // namespace

void AddTable2Command(CLI::App& app) {
  auto cmd = std::make_shared<Table2Command>();
  CLI::App* sub = app.add_subcommand("table2",
                                     "The paper's Table 2: five trial lenses; per lens a capture (modelled "
                                     "by wave optics, not photographed, "
                                     "unless photographs are given), the tree's simulation of the corrected "
                                     "reference with and without chromatic "
                                     "aberration, SSIM and PSNR. Writes DIR/table2.csv, DIR/table2.md, "
                                     "per-row images and JSON, and with --sweeps "
                                     "DIR/sweeps.csv.");
  Table2Options& o = cmd->o;
  sub->add_option("--out", cmd->out_dir, "output folder")->required();
  sub->add_option("--row", cmd->rows, "run only these rows (1..5; repeatable)")->check(CLI::Range(1, 5));
  sub->add_flag("--sweeps", cmd->sweeps,
                "also write sweeps.csv: ISO 100..6400, wrong vertex distance, wrong axis");
  sub->add_option(
      "--photos", cmd->photos_dir,
      "folder of photographs: rowN/reference.{jpg,png} (no lens) and rowN/capture.{jpg,png} (with the "
      "row's lens), plus layout.json (white patches, focal_px, distance_m in the photographs' pixels)");
  sub->add_option("--reference", cmd->reference, "one row's photograph without the lens (with --row N)");
  sub->add_option("--capture", cmd->capture, "that row's photograph through the lens");
  sub->add_option("--layout", cmd->layout_path, "chart layout JSON in the photographs' pixels");
  sub->add_flag(
      "--calibrate,!--no-calibrate", cmd->calibrate,
      "fit each row's corrections (magnification, axis, pose, gain, dispersion) from its reference and "
      "capture with the calibration (lgtsim calibrate's fit) and simulate with them, reporting the "
      "nominal appendix-A corrections' figures beside them (default: on; --no-calibrate: nominal only)");
  sub->add_option("--corrections", cmd->corrections_dir,
                  "folder of rowN.json corrections (geometry, gain, powers: the keys of rowN_result.json's "
                  "\"corrections\", or lgtsim calibrate's JSON) replacing the nominal appendix-A ones");
  sub->add_option("--width", o.chart.width, "modelled chart width, px")
      ->check(WholeInRange(16, kMaxImageSide))
      ->capture_default_str();
  sub->add_option("--height", o.chart.height, "modelled chart height, px")
      ->check(WholeInRange(16, kMaxImageSide))
      ->capture_default_str();
  sub->add_option("--focal-px", o.chart.focal_px, "focal length in pixels (the paper's camera)")
      ->check(InRange(kMinFocalPx, kMaxFocalPx, "px"))
      ->capture_default_str();
  sub->add_option("--distance", o.chart.distance_m, "chart distance, m")
      ->check(InRange(0.1, 100, "m"))
      ->capture_default_str();
  AddTrialLensOptions(sub, o.vertex_m, o.transmission);
  AddCameraOptions(sub, o.camera);
  sub->add_option("--seed", o.seed, "noise seed")->check(WholeInRange(0, kMaxSeed))->capture_default_str();
  sub->add_option("--rays", o.rays, "pupil-grid rays (0: >= 314 and ~1/6 px apart at the chart)")
      ->check(WholeInRange(0, kMaxPupilRays))
      ->capture_default_str();
  sub->add_flag("!--no-images", cmd->save_images, "write only the tables");
  AddThreadsOption(sub, cmd->threads);
  sub->callback([cmd] { cmd->Run(); });
}

}  // namespace lgtsim::cli
