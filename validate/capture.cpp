#include "validate/capture.h"

#include <cmath>
#include <numbers>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "core/image.h"
#include "core/pupil.h"
#include "validate/metrics.h"
#include "validate/wave_psf.h"

namespace lgtsim {

namespace {

// A standard normal from two hashed uniforms (Box-Muller).
double Gaussian(uint64_t key) {
  const double u1 = UniformFromHash(Hash64(key * 2 + 1)), u2 = UniformFromHash(Hash64(key * 2 + 2));
  return std::sqrt(-2 * std::log(1 - u1)) * std::cos(2 * std::numbers::pi * u2);
}

// The vergence error per channel and meridian the camera pupil sees.
struct ChannelDefocus {
  std::array<double, 3> axis{}, across{};
  double axis_deg = 0;
};

ChannelDefocus DefocusFor(double distance_m, const std::optional<TrialLens>& lens, const CameraModel& cam) {
  const double base = 1 / cam.focus_m - 1 / distance_m;
  ChannelDefocus d;
  d.axis.fill(base);
  d.across.fill(base);
  if (lens) {
    const LensOptics o = LensOpticsFor(*lens, cam.chromatic);
    for (int c = 0; c < 3; ++c) {
      d.axis[c] += o.power_axis_D[c];
      d.across[c] += o.power_across_D[c];
    }
    d.axis_deg = lens->axis_deg;
  }
  return d;
}

}  // namespace

std::array<cv::Mat, 3> CapturePsfs(double distance_m, const std::optional<TrialLens>& lens,
                                   const CameraModel& cam) {
  const ChannelDefocus d = DefocusFor(distance_m, lens, cam);
  std::array<cv::Mat, 3> psfs;
  for (int c = 0; c < 3; ++c) {
    WavePsfSpec s;
    s.pupil_mm = cam.pupil_mm;
    s.wavelength_nm = cam.wavelength_nm[c];
    s.defocus_axis_D = d.axis[c];
    s.defocus_across_D = d.across[c];
    s.axis_deg = d.axis_deg;
    s.focal_px = cam.focal_px;
    psfs[c] = WavePointSpread(s);
  }
  return psfs;
}

namespace {

void ValidateCapture(const cv::Mat& chart, double distance_m, const std::optional<TrialLens>& lens,
                     const CameraModel& cam) {
  Require(chart.type() == CV_32FC3 && !chart.empty(), "capture: the chart must be a linear RGB image");
  Require(std::isfinite(distance_m) && distance_m > 0, "capture: chart distance must be > 0 m");
  Require(cam.focal_px > 0 && std::isfinite(cam.focal_px), "capture: focal length must be > 0 px");
  Require(cam.pupil_mm > 0 && cam.focus_m > 0, "capture: pupil and focus distance must be > 0");
  Require(cam.full_well_e > 0 && cam.read_noise_e >= 0 && cam.white_level > 0 && cam.white_level <= 1,
          "capture: full well > 0, read noise >= 0, white level in (0, 1]");
  Require(cam.jpeg_quality >= 0 && cam.jpeg_quality <= 100,
          "capture: JPEG quality must be 1..100 (0: no JPEG)");
  if (lens) ValidateTrialLens(*lens);
}

// The magnifications each channel is resampled with (all 1 without a lens).
struct ChannelMagnification {
  std::array<double, 3> axis{1, 1, 1}, across{1, 1, 1};
};

// Step 1: each channel magnified about the image centre (lateral colour:
// its own M_c), resampled bilinearly. Split copies: warpAffine never writes
// into the caller's image.
std::vector<cv::Mat> MagnifiedChannels(const cv::Mat& chart, const TrialLens& lens, const LensOptics& optics,
                                       bool lateral, ChannelMagnification& m) {
  std::vector<cv::Mat> ch;
  cv::split(chart, ch);
  for (int c = 0; c < 3; ++c) {
    m.axis[c] = lateral ? optics.mag_axis_c[c] : optics.mag_axis;
    m.across[c] = lateral ? optics.mag_across_c[c] : optics.mag_across;
    const cv::Matx23d map = MagnificationMap(m.axis[c], m.across[c], lens.axis_deg, chart.size());
    cv::Mat warped;
    cv::warpAffine(ch[c], warped, cv::Mat(map), chart.size(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
    ch[c] = warped;
  }
  return ch;
}

// Step 2: each channel convolved with its wave PSF (filter2D correlates: flipped).
void BlurChannels(const std::array<cv::Mat, 3>& psfs, std::vector<cv::Mat>& ch) {
  for (int c = 0; c < 3; ++c) {
    cv::Mat k, out;
    cv::flip(psfs[c], k, -1);
    k.convertTo(k, CV_32F);
    cv::filter2D(ch[c], out, CV_32F, k, cv::Point(-1, -1), 0, cv::BORDER_REPLICATE);
    ch[c] = out;
  }
}

// Steps 3-4: electrons (`white_electrons` for the chart's white), shot and
// read noise, back to a linear fraction of full scale, clipped to [0, 1].
void Expose(double white_electrons, const CameraModel& cam, uint64_t seed, std::vector<cv::Mat>& ch) {
  for (int c = 0; c < 3; ++c) {
    for (int r = 0; r < ch[c].rows; ++r) {
      float* p = ch[c].ptr<float>(r);
      for (int x = 0; x < ch[c].cols; ++x) {
        double e = std::max(0.0, static_cast<double>(p[x])) * white_electrons;
        if (cam.noise) {
          const uint64_t key = (Hash64(seed) ^ ((static_cast<uint64_t>(r) * ch[c].cols + x) * 3 + c)) * 2;
          e += std::sqrt(e) * Gaussian(key) + cam.read_noise_e * Gaussian(key + 1);
        }
        p[x] = static_cast<float>(std::min(1.0, std::max(0.0, e / cam.full_well_e)));
      }
    }
  }
}

// Step 5: sRGB, 8 bits, JPEG (OpenCV wants BGR) or PNG without JPEG, decoded back.
void Encode(const std::vector<cv::Mat>& ch, int jpeg_quality, CaptureResult& r) {
  cv::Mat linear, bgr;
  cv::merge(ch, linear);
  cv::cvtColor(EncodeEightBit(linear), bgr, cv::COLOR_RGB2BGR);
  if (jpeg_quality > 0)
    Require(cv::imencode(".jpg", bgr, r.jpeg, {cv::IMWRITE_JPEG_QUALITY, jpeg_quality}),
            "capture: JPEG encoding failed");
  else  // no JPEG (to isolate the codec's effects): the 8-bit image, losslessly as PNG
    Require(cv::imencode(".png", bgr, r.jpeg), "capture: PNG encoding failed");
  const cv::Mat decoded = cv::imdecode(r.jpeg, cv::IMREAD_COLOR);
  Require(!decoded.empty(), "capture: JPEG decoding failed");
  cv::cvtColor(decoded, r.image, cv::COLOR_BGR2RGB);
}

nlohmann::json CaptureTruth(const cv::Mat& chart, double distance_m, const std::optional<TrialLens>& lens,
                            const CameraModel& cam, uint64_t seed, const std::array<cv::Mat, 3>& psfs,
                            double white_electrons, const LensOptics& optics, const ChannelMagnification& m) {
  nlohmann::json t;
  t["model"] = "wave-optics capture model (validate/capture.h), not a photograph";
  t["width"] = chart.cols;
  t["height"] = chart.rows;
  t["distance_m"] = distance_m;
  t["seed"] = seed;
  t["camera"] = {{"focal_px", cam.focal_px},
                 {"pupil_mm", cam.pupil_mm},
                 {"focus_m", cam.focus_m},
                 {"wavelength_nm", cam.wavelength_nm},
                 {"full_well_e", cam.full_well_e},
                 {"read_noise_e", cam.read_noise_e},
                 {"white_level", cam.white_level},
                 {"jpeg_quality", cam.jpeg_quality},
                 {"noise", cam.noise},
                 {"chromatic", cam.chromatic},
                 {"lateral_colour", cam.chromatic && cam.lateral_colour}};
  const ChannelDefocus d = DefocusFor(distance_m, lens, cam);
  t["defocus_axis_D"] = d.axis;
  t["defocus_across_D"] = d.across;
  std::array<int, 3> psf_sizes{};
  for (int c = 0; c < 3; ++c) psf_sizes[c] = psfs[c].cols;
  t["psf_size_px"] = psf_sizes;
  t["gain"] = white_electrons / (cam.white_level * cam.full_well_e);  // brightness relative to the reference
  t["white_electrons"] = white_electrons;
  if (!lens) {
    t["lens"] = nullptr;
    return t;
  }
  t["lens"] = {{"sphere_D", lens->sphere_D},
               {"cylinder_D", lens->cylinder_D},
               {"axis_deg", lens->axis_deg},
               {"vertex_m", lens->vertex_m},
               {"transmission", lens->transmission}};
  t["magnification_axis"] = optics.mag_axis;
  t["magnification_across"] = optics.mag_across;
  t["magnification_axis_per_channel"] = m.axis;  // the M_c each channel was resampled with (R, G, B)
  t["magnification_across_per_channel"] = m.across;
  t["effective_power_axis_D"] = optics.power_axis_D;
  t["effective_power_across_D"] = optics.power_across_D;
  t["nominal_effective_power_axis_D"] = optics.nominal_axis_D;
  t["nominal_effective_power_across_D"] = optics.nominal_across_D;
  return t;
}

}  // namespace

CaptureResult CaptureChart(const cv::Mat& chart, double distance_m, const std::optional<TrialLens>& lens,
                           const CameraModel& cam, uint64_t seed) {
  ValidateCapture(chart, distance_m, lens, cam);
  LensOptics optics;
  ChannelMagnification m;
  std::vector<cv::Mat> ch;
  if (lens) {
    optics = LensOpticsFor(*lens, cam.chromatic, distance_m);  // the chart's distance in M
    ch = MagnifiedChannels(chart, *lens, optics, cam.chromatic && cam.lateral_colour, m);  // 1.
  } else {
    cv::split(chart, ch);
  }
  const std::array<cv::Mat, 3> psfs = CapturePsfs(distance_m, lens, cam);
  BlurChannels(psfs, ch);  // 2.
  const double white_electrons = cam.white_level * cam.full_well_e * (lens ? lens->transmission : 1.0);
  Expose(white_electrons, cam, seed, ch);  // 3-4.
  CaptureResult r;
  Encode(ch, cam.jpeg_quality, r);  // 5.
  r.truth = CaptureTruth(chart, distance_m, lens, cam, seed, psfs, white_electrons, optics, m);
  return r;
}

}  // namespace lgtsim
