// lgtsim compare: SSIM and PSNR of two 8-bit images (optics-model.md, "Metrics").
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>

#include <nlohmann/json.hpp>

#include "app/cli_options.h"
#include "app/commands.h"
#include "core/error.h"
#include "core/image.h"
#include "core/text_io.h"
#include "validate/metrics.h"

namespace lgtsim::cli {

namespace {

struct CompareCommand {
  std::string a_path, b_path, roi, ssim_map, json_path;

  void Run() const {
    // Check every output name before any work, so a bad one leaves nothing behind.
    if (!ssim_map.empty()) RequireWritableImagePath(ssim_map);
    if (!json_path.empty()) RequireWritableTextPath(json_path);
    RequireDistinctFiles({{"--ssim-map", ssim_map}, {"--json", json_path}}, {{"A", a_path}, {"B", b_path}});
    const cv::Mat a = ReadEightBit(a_path), b = ReadEightBit(b_path);
    Require(a.size() == b.size(), "cannot compare '" + a_path + "' (" + std::to_string(a.cols) + "x" +
                                      std::to_string(a.rows) + ") with '" + b_path + "' (" +
                                      std::to_string(b.cols) + "x" + std::to_string(b.rows) +
                                      "): the images differ in size");
    CompareOptions options;
    if (!roi.empty()) options.roi = ParseCrop(roi, a.size(), "--roi");
    options.want_map = !ssim_map.empty();
    const ImageComparison r = Compare(a, b, options);
    std::printf("ssim %.6f (R %.6f, G %.6f, B %.6f)\npsnr %s dB (R %s, G %s, B %s)\n", r.ssim,
                r.ssim_per_channel[0], r.ssim_per_channel[1], r.ssim_per_channel[2],
                FormatDecibels(r.psnr, 4).c_str(), FormatDecibels(r.psnr_per_channel[0], 4).c_str(),
                FormatDecibels(r.psnr_per_channel[1], 4).c_str(),
                FormatDecibels(r.psnr_per_channel[2], 4).c_str());
    if (!ssim_map.empty()) {
      cv::Mat map32;
      r.ssim_map.convertTo(map32, CV_32F);
      WriteImage(ssim_map, map32, /*encode_srgb=*/false);
    }
    if (!json_path.empty()) {
      nlohmann::json j = ComparisonJson(r);
      j["a"] = a_path;
      j["b"] = b_path;
      if (!roi.empty()) j["roi"] = {options.roi.x, options.roi.y, options.roi.width, options.roi.height};
      WriteTextFile(json_path, j.dump(2) + "\n");
    }
  }
};

}  // namespace

void AddCompareCommand(CLI::App& app) {
  auto cmd = std::make_shared<CompareCommand>();
  CLI::App* sub = app.add_subcommand("compare",
                                     "SSIM (Wang et al. 2004: Gaussian 11x11, sigma 1.5, K1 0.01, K2 0.03, L "
                                     "255, 5-pixel border left out, colour "
                                     "= mean of channel means) and PSNR (pooled MSE) of two 8-bit sRGB "
                                     "images, as scikit-image computes them. "
                                     "16-bit and float files are encoded to 8-bit sRGB first. Identical "
                                     "images give PSNR inf, written in JSON "
                                     "as the string \"inf\".");
  sub->add_option("A", cmd->a_path, "reference image (PNG, JPEG, ...)")->required();
  sub->add_option("B", cmd->b_path, "test image, same size")->required();
  sub->add_option("--roi", cmd->roi,
                  "compare only the region X,Y,W,H (pixels); both images are cropped first");
  sub->add_option(
      "--ssim-map", cmd->ssim_map,
      "write the per-channel local SSIM map (the ROI's size; 8-bit files store it clamped to [0, 1], "
      "EXR/TIFF/PFM as is)");
  sub->add_option(
      "--json", cmd->json_path,
      "write {\"ssim\", \"psnr\", \"mse\", \"ssim_per_channel\": [r, g, b], \"psnr_per_channel\", ...}");
  sub->callback([cmd] { cmd->Run(); });
}

}  // namespace lgtsim::cli
