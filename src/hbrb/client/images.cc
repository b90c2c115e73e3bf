#include "hbrb/client/images.h"

#include "hbrb/client/client.h"
#include "hbrb/features/features.h"
#include "hbrb/util/error.h"

namespace hbrb::client {

namespace {
ImageFeatures ExtractImage(const std::string& path, int max_features) {
  OrbOptions options;
  options.max_features = max_features;
  return ExtractOrbFromFile(path, options);
}
}  // namespace

std::vector<std::uint8_t> ImageDescriptors(const std::string& path, int max_features) {
  return ExtractImage(path, max_features).descriptors;
}

Frame ImageFrame(const std::string& path, int max_features) {
  ImageFeatures features = ExtractImage(path, max_features);
  Frame frame;
  frame.descriptors = std::move(features.descriptors);
  frame.keypoints = std::move(features.keypoints);
  return frame;
}

}  // namespace hbrb::client
