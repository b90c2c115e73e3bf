// The ORB options every program takes (features/orb_flags.h): bad options
// and files are named; enlarging a small image finds more keypoints, reported
// in the coordinates of the image as read.
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "hbrb/features/features.h"
#include "test_support.h"

namespace hbrb::testing {
namespace {

TEST(OrbOptions, OptionsOutsideTheirRangesAreNamed) {
  const auto refused = [](OrbOptions options, const std::string& field) {
    try {
      options.Check();
      ADD_FAILURE() << field << " accepted";
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  };
  OrbOptions options;
  EXPECT_NO_THROW(options.Check());
  options.upscale = 0.5;
  refused(options, "upscale");
  options = {};
  options.scale_factor = 1.0f;
  refused(options, "scale_factor");
  options = {};
  options.levels = 0;
  refused(options, "levels");
  options = {};
  options.wta_k = 5;
  refused(options, "wta_k");
  options = {};
  options.max_features = (1 << 20) + 1;
  refused(options, "max_features");
  options = {};
  options.fast_threshold = 256;
  refused(options, "fast_threshold");
  options = {};
  options.cell_size = 4;
  refused(options, "cell_size");
  // Checked before the image is read, by every entry point.
  options.cell_size = 4;
  const std::uint8_t pixels[64 * 64] = {};
  EXPECT_EQ(ErrorCodeOf([&] { ExtractOrb(pixels, 64, 64, 64, options); }),
            ErrorCode::kInvalidArgument);
  options = {};
  options.upscale = 2;
  EXPECT_EQ(ErrorCodeOf([&] { ExtractOrbFromFile("/nonexistent/frame.png", options); }),
            ErrorCode::kNotFound);
}

TEST(OrbOptions, UpscalingASmallImageFindsMoreKeypointsInItsOwnCoordinates) {
  const std::filesystem::path source = DataPath("eval/rtabmap-loops/images/1.jpg");
  if (source.empty()) GTEST_SKIP() << "shared data missing: eval/rtabmap-loops/images/1.jpg";
  TempDir dir;
  cv::Mat small;
  cv::resize(cv::imread(source.string(), cv::IMREAD_GRAYSCALE), small, cv::Size(160, 120), 0, 0,
             cv::INTER_AREA);
  const std::string path = (dir.path() / "small.png").string();
  ASSERT_TRUE(cv::imwrite(path, small));

  OrbOptions options;
  options.max_features = 2000;
  const ImageFeatures plain = ExtractOrbFromFile(path, options);
  options.upscale = 2;
  const ImageFeatures enlarged = ExtractOrbFromFile(path, options);
  // The same as extracting from the image enlarged by hand.
  cv::Mat by_hand;
  cv::resize(small, by_hand, cv::Size(), 2, 2, cv::INTER_LINEAR);
  OrbOptions plain_options = options;
  plain_options.upscale = 1;
  EXPECT_EQ(enlarged.descriptors,
            ExtractOrb(by_hand.data, by_hand.cols, by_hand.rows, by_hand.step[0], plain_options)
                .descriptors);
  EXPECT_GE(enlarged.keypoints.size(), plain.keypoints.size() * 3 / 2)
      << plain.keypoints.size() << " keypoints as read, " << enlarged.keypoints.size()
      << " enlarged";
  EXPECT_EQ(enlarged.descriptors.size(), enlarged.keypoints.size() * kDescriptorBytes);
  for (const Keypoint& keypoint : enlarged.keypoints) {
    EXPECT_GE(keypoint.x, 0);
    EXPECT_LT(keypoint.x, 160);
    EXPECT_GE(keypoint.y, 0);
    EXPECT_LT(keypoint.y, 120);
  }
}

}  // namespace
}  // namespace hbrb::testing
