// Eye charts for the lens-capture experiment (paper section 5.2): rows of
// tumbling-E optotypes sized in logMAR for a viewing distance, dot fiducials
// over the field and white patches, drawn with OpenCV (no font files) and
// supersampled so edges are area-weighted.
//
// The chart image is the scene the camera sees at `distance_m`: one chart
// pixel subtends 1 / focal_px radians, so a letter of logMAR v (height five
// times the minimum angle of resolution, MAR = 10^v arcmin) is
// focal_px * 5 * 10^v * pi / 10800 pixels tall, and one pixel is
// distance_m / focal_px metres on the wall. The default focal length is the
// paper's camera (20 mm lens, Canon T6 pixel pitch 22.3 mm / 5184 = 4.30 um).
//
// ChartLayout is what the calibration reads, in pixel coordinates of the
// chart image (x right, y down, pixel centres at integers). Its JSON keys:
//   {"width", "height", "distance_m", "focal_px",
//    "fiducials": [{"x", "y", "radius_px"}],       dark dots, centre and radius
//    "white_patches": [{"x", "y", "w", "h"}],      pixels [x, x+w) x [y, y+h), kept
//                                                  free of ink by a margin
//    "optotypes": [{"logmar", "x", "y", "size_px", "orientation_deg"}]}
//                                                  centre, letter height; the E's
//                                                  open side points at orientation_deg
//                                                  (0 right, 90 up, counter-clockwise)
// plus "pixel_pitch_m", "ink", "white" and "margin_px" (how far ink stays
// from every white patch), and, with ChartOptions::step_wedge,
//    "grey_steps": [{"x", "y", "w", "h", "reflectance"}]  a grey step wedge
//                                                  below the letters, linear
//                                                  reflectance per step (a
//                                                  printed one should be measured)
#pragma once
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include <cstdint>
#include <string>
#include <vector>

namespace lgtsim {

// The paper's camera: f = 20 mm over a 22.3 mm / 5184 px sensor pitch.
inline constexpr double kPaperCameraFocalPx = 20.0 / (22.3 / 5184.0);

struct ChartOptions {
  int width = 1000, height = 700;  // pixels
  double distance_m = 7.0;         // viewing distance
  double focal_px = kPaperCameraFocalPx;
  double logmar_max = 1.0;  // largest row wanted; rows that do not fit are left out
  double logmar_min = 0.0;  // smallest row
  double logmar_step = 0.1;
  int letters_per_row = 5;
  double white = 1.0, ink = 0.0;  // linear reflectance of paper and print
  uint64_t seed = 1;              // E orientations
  int supersample = 4;            // drawing resolution per pixel and axis
  // Dot fiducials: along the top and bottom, and between them on each side.
  int fiducials_per_row = 9, fiducials_per_side = 5;
  double fiducial_radius_px = 0;  // 0: 2.3 % of the short side (16 px at 1000 x 700)
  // A grey step wedge (kStepWedgeReflectance) in a strip between the letters
  // and the bottom row of dots, for the calibration's tone curve; the letters
  // then keep within 33 % of the half-height.
  bool step_wedge = false;
};

// The step wedge's linear reflectances (as a fraction of `white`), darkest first.
inline constexpr double kStepWedgeReflectance[] = {0.05, 0.1, 0.15, 0.25, 0.35, 0.5, 0.65, 0.8};

struct Fiducial {
  double x = 0, y = 0, radius_px = 0;
};
struct WhitePatch {
  int x = 0, y = 0, w = 0, h = 0;
};
struct GreyStep {
  int x = 0, y = 0, w = 0, h = 0;
  double reflectance = 0;
};  // pixels [x, x+w) x [y, y+h)
struct Optotype {
  double logmar = 0, x = 0, y = 0, size_px = 0;
  int orientation_deg = 0;
};

struct ChartLayout {
  int width = 0, height = 0;
  double distance_m = 0, focal_px = 0;
  double white = 1, ink = 0;
  int margin_px = 0;
  std::vector<Fiducial> fiducials;
  std::vector<WhitePatch> white_patches;
  std::vector<GreyStep> grey_steps;
  std::vector<Optotype> optotypes;
};

struct Chart {
  cv::Mat image;  // CV_32FC3 linear RGB (grey), values in [ink, white]
  ChartLayout layout;
};

// Letter height in pixels for logMAR `logmar` at one pixel = 1 / focal_px rad.
double OptotypeSizePx(double logmar, double focal_px);

// Draws the chart; throws when the options leave no room for a row of letters.
Chart DrawChart(const ChartOptions& options);

nlohmann::json ChartLayoutToJson(const ChartLayout& layout);
ChartLayout ChartLayoutFromJson(const nlohmann::json& j);  // throws on missing keys
void WriteChartLayout(const std::string& path, const ChartLayout& layout);
ChartLayout ReadChartLayout(const std::string& path);
// "chart.png" -> "chart.json" beside it.
std::string DefaultLayoutPath(const std::string& chart_path);

}  // namespace lgtsim
