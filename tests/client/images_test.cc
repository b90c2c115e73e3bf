// The client's ORB extraction options: the defaults extract exactly as
// hbrb_train does; enlarging a small image finds more keypoints, reported in
// the coordinates of the image as read; bad options and files are named.
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "hbrb/client/images.h"
#include "test_support.h"

namespace hbrb::testing {
namespace {

using client::ImageOptions;

TEST(ClientImages, OptionsOutsideTheirRangesAreNamed) {
  const auto refused = [](ImageOptions options, const std::string& field) {
    try {
      options.Check();
      ADD_FAILURE() << field << " accepted";
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  };
  ImageOptions options;
  EXPECT_NO_THROW(options.Check());
  options.upscale = 0.5;
  refused(options, "upscale");
  options = {};
  options.orb.scale_factor = 1.0f;
  refused(options, "scale_factor");
  options = {};
  options.orb.levels = 0;
  refused(options, "levels");
  options = {};
  options.orb.fast_threshold = 5;  // Below min_fast_threshold (7).
  refused(options, "min_fast_threshold");
  options = {};
  options.upscale = 2;
  EXPECT_EQ(ErrorCodeOf([&] { client::ImageFrame("/nonexistent/frame.png", options); }),
            ErrorCode::kNotFound);
}

TEST(ClientImages, UpscalingASmallImageFindsMoreKeypointsInItsOwnCoordinates) {
  const std::filesystem::path source = DataPath("eval/rtabmap-loops/images/1.jpg");
  if (source.empty()) GTEST_SKIP() << "shared data missing: eval/rtabmap-loops/images/1.jpg";
  TempDir dir;
  cv::Mat small;
  cv::resize(cv::imread(source.string(), cv::IMREAD_GRAYSCALE), small, cv::Size(160, 120), 0, 0,
             cv::INTER_AREA);
  const std::string path = (dir.path() / "small.png").string();
  ASSERT_TRUE(cv::imwrite(path, small));

  ImageOptions options;
  options.orb.max_features = 2000;
  // The defaults are hbrb_train's extraction, bit for bit.
  EXPECT_EQ(client::ImageDescriptors(path, options),
            ExtractOrbFromFile(path, options.orb).descriptors);
  const Frame plain = client::ImageFrame(path, options);
  options.upscale = 2;
  const Frame enlarged = client::ImageFrame(path, options);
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
