#include "hbrb/client/images.h"

#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "hbrb/util/error.h"

namespace hbrb::client {

namespace {

ImageFeatures ExtractImage(const std::string& path, const ImageOptions& options) {
  if (options.upscale == 1.0) return ExtractOrbFromFile(path, options.orb);
  // Read as ExtractOrbFromFile reads (the same errors), then enlarge.
  if (!std::filesystem::exists(path)) throw Error(ErrorCode::kNotFound, path + ": no such image");
  cv::Mat gray;
  try {
    gray = cv::imread(path, cv::IMREAD_GRAYSCALE);
  } catch (const cv::Exception& e) {
    throw Error(ErrorCode::kCorrupt, path + ": cannot decode image: " + e.what());
  }
  if (gray.empty()) throw Error(ErrorCode::kCorrupt, path + ": cannot decode image");
  cv::Mat enlarged;
  cv::resize(gray, enlarged, cv::Size(), options.upscale, options.upscale, cv::INTER_LINEAR);
  ImageFeatures features =
      ExtractOrb(enlarged.data, enlarged.cols, enlarged.rows, enlarged.step[0], options.orb);
  const auto scale = static_cast<float>(1.0 / options.upscale);
  for (Keypoint& keypoint : features.keypoints) {
    keypoint.x *= scale;
    keypoint.y *= scale;
    keypoint.size *= scale;
  }
  return features;
}

}  // namespace

void ImageOptions::Check() const {
  const auto fail = [](const std::string& message) {
    throw Error(ErrorCode::kInvalidArgument, "image options: " + message);
  };
  if (orb.max_features < 1 || orb.max_features > (1 << 20)) fail("max_features: 1 to 1048576");
  if (!(orb.scale_factor > 1.0f && orb.scale_factor <= 4.0f))
    fail("scale_factor: above 1, at most 4");
  if (orb.levels < 1 || orb.levels > 32) fail("levels: 1 to 32");
  if (orb.fast_threshold < 1 || orb.fast_threshold > 255) fail("fast_threshold: 1 to 255");
  if (orb.min_fast_threshold < 1 || orb.min_fast_threshold > orb.fast_threshold) {
    fail("min_fast_threshold: 1 to fast_threshold");
  }
  if (!(upscale >= 1.0 && upscale <= 8.0)) fail("upscale: 1 to 8");
}

std::vector<std::uint8_t> ImageDescriptors(const std::string& path, const ImageOptions& options) {
  return ExtractImage(path, options).descriptors;
}

Frame ImageFrame(const std::string& path, const ImageOptions& options) {
  ImageFeatures features = ExtractImage(path, options);
  Frame frame;
  frame.descriptors = std::move(features.descriptors);
  frame.keypoints = std::move(features.keypoints);
  return frame;
}

}  // namespace hbrb::client
