// The precision/recall plots: a curve at precision 1 inside the frame, the
// operating point marked, colours by palette index.
#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "hbrb/eval/loop_eval.h"
#include "test_support.h"

namespace hbrb {
namespace {

bool HasColor(const cv::Mat& image, int x, int y, const std::array<std::uint8_t, 3>& color) {
  const cv::Vec3b p = image.at<cv::Vec3b>(y, x);
  return p[0] == color[0] && p[1] == color[1] && p[2] == color[2];
}

// Pixels of exactly `color` in the box [x0, x1] x [y0, y1].
int CountColor(const cv::Mat& image, const std::array<std::uint8_t, 3>& color, int x0, int y0,
               int x1, int y1) {
  int count = 0;
  for (int y = std::max(y0, 0); y <= std::min(y1, image.rows - 1); ++y) {
    for (int x = std::max(x0, 0); x <= std::min(x1, image.cols - 1); ++x) {
      count += HasColor(image, x, y, color);
    }
  }
  return count;
}

cv::Mat Render(const std::string& path, const std::vector<NamedCurve>& curves) {
  WritePrCurvePng(path, "test", curves);
  return cv::imread(path, cv::IMREAD_COLOR);
}

TEST(PrPlot, CurveAtFullPrecisionIsDrawnInsideTheFrame) {
  testing::TempDir dir;
  const std::vector<PrPoint> perfect = {
      {2.0, 2, 2, 1.0, 0.1}, {1.0, 5, 5, 1.0, 0.4}, {0.5, 8, 8, 1.0, 0.7}};
  const std::vector<PrPoint> lower = {{1.0, 10, 9, 0.9, 0.5}, {0.2, 20, 15, 0.75, 0.8}};
  const std::vector<NamedCurve> curves = {{"perfect", perfect, 2}, {"lower", lower, 4}};
  const cv::Mat image = Render((dir.path() / "pr.png").string(), curves);
  ASSERT_FALSE(image.empty());
  const PrPlotLayout layout = PrCurveLayout(curves);
  EXPECT_EQ(image.cols, layout.width);
  EXPECT_EQ(image.rows, layout.height);
  EXPECT_GT(layout.precision_top, 1.0);
  EXPECT_DOUBLE_EQ(layout.precision_floor, 0.7);
  const std::array<std::uint8_t, 3> black = {0, 0, 0};
  const std::array<std::uint8_t, 3> color = PrCurveColor(2);
  // The frame is where the layout says: its top side black across the plot,
  // the curve at precision 1 not drawn over it.
  for (int x = layout.frame_left; x <= layout.frame_right; ++x) {
    ASSERT_TRUE(HasColor(image, x, layout.frame_top, black)) << "column " << x;
  }
  // The curve's pixels: all strictly inside the frame, on the row of precision 1.
  int inside = 0;
  int top_row = layout.height;
  for (int y = 0; y < image.rows; ++y) {
    for (int x = layout.frame_left; x <= layout.frame_right; ++x) {
      if (!HasColor(image, x, y, color)) continue;
      top_row = std::min(top_row, y);
      inside += y > layout.frame_top && y < layout.frame_bottom;
    }
  }
  EXPECT_GT(top_row, layout.frame_top);
  const std::array<int, 2> at_full_precision = layout.Pixel(0.4, 1.0);
  EXPECT_GT(at_full_precision[1], layout.frame_top + 10);
  EXPECT_TRUE(HasColor(image, at_full_precision[0], at_full_precision[1], color));
  EXPECT_GT(inside, 200);  // The line from recall 0.1 to 0.7, 2 pixels thick.
}

TEST(PrPlot, OperatingPointIsMarkedAndExplained) {
  testing::TempDir dir;
  const std::vector<PrPoint> curve = {
      {2.0, 2, 2, 1.0, 0.1}, {1.0, 5, 5, 1.0, 0.3}, {0.2, 20, 15, 0.75, 0.9}};
  const PrPoint operating{0.5, 10, 9, 0.9, 0.6};  // On the segment, away from its markers.
  NamedCurve marked{"marked", curve, 3};
  marked.operating_point = operating;
  const NamedCurve plain{"plain", curve, 3};
  const cv::Mat with = Render((dir.path() / "with.png").string(), {marked});
  const cv::Mat without = Render((dir.path() / "without.png").string(), {plain});
  ASSERT_FALSE(with.empty());
  ASSERT_FALSE(without.empty());
  const PrPlotLayout layout = PrCurveLayout({marked});
  const std::array<int, 2> p = layout.Pixel(operating.recall, operating.precision);
  const std::array<std::uint8_t, 3> color = PrCurveColor(3);
  const std::array<std::uint8_t, 3> black = {0, 0, 0};
  // A filled diamond of the curve's colour (radius 9) outlined in black,
  // where the plain curve has only its 2-pixel line.
  const int marked_fill = CountColor(with, color, p[0] - 6, p[1] - 6, p[0] + 6, p[1] + 6);
  const int plain_fill = CountColor(without, color, p[0] - 6, p[1] - 6, p[0] + 6, p[1] + 6);
  EXPECT_GT(marked_fill, 80);
  EXPECT_LT(plain_fill, 40);
  EXPECT_TRUE(HasColor(with, p[0], p[1] - 9, black));
  EXPECT_TRUE(HasColor(with, p[0] + 9, p[1], black));
  EXPECT_GT(CountColor(with, black, p[0] - 10, p[1] - 10, p[0] + 10, p[1] + 10),
            CountColor(without, black, p[0] - 10, p[1] - 10, p[0] + 10, p[1] + 10) + 20);
  // The legend gains a row (a hollow diamond and its text) at its bottom:
  // more dark pixels in the legend area than without.
  const int legend_bottom = layout.frame_bottom - 8;
  auto dark = [&](const cv::Mat& image) {
    int count = 0;
    for (int y = legend_bottom - 30; y < legend_bottom; ++y) {
      for (int x = layout.frame_left + 20; x < layout.frame_left + 360; ++x) {
        const cv::Vec3b v = image.at<cv::Vec3b>(y, x);
        count += v[0] < 100 && v[1] < 100 && v[2] < 100;
      }
    }
    return count;
  };
  EXPECT_GT(dark(with), dark(without) + 50);
}

TEST(PrPlot, PaletteIndexDecidesTheColour) {
  testing::TempDir dir;
  const std::vector<PrPoint> curve = {{1.0, 5, 5, 1.0, 0.3}, {0.2, 20, 15, 0.8, 0.9}};
  // The same curve at palette index 6, first or second in the list.
  const cv::Mat first = Render((dir.path() / "a.png").string(), {{"x", curve, 6}, {"y", {}, 1}});
  const cv::Mat second = Render((dir.path() / "b.png").string(), {{"y", {}, 1}, {"x", curve, 6}});
  const PrPlotLayout layout = PrCurveLayout({{"x", curve, 6}});
  const std::array<int, 2> p = layout.Pixel(0.3, 1.0);
  for (const cv::Mat* image : {&first, &second}) {
    ASSERT_FALSE(image->empty());
    EXPECT_TRUE(HasColor(*image, p[0], p[1], PrCurveColor(6)));
  }
  EXPECT_EQ(PrCurveColor(10), PrCurveColor(0));  // Cycled.
  // Ten colours, all different and none a grey (antialiased text is grey).
  for (int a = 0; a < 10; ++a) {
    const std::array<std::uint8_t, 3> bgr = PrCurveColor(a);
    EXPECT_FALSE(bgr[0] == bgr[1] && bgr[1] == bgr[2]) << "palette colour " << a << " is grey";
    for (int b = 0; b < a; ++b) EXPECT_NE(PrCurveColor(a), PrCurveColor(b)) << a << " " << b;
  }
}

}  // namespace
}  // namespace hbrb
