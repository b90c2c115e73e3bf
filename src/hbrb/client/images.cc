#include "hbrb/client/images.h"

#include <utility>

namespace hbrb::client {

std::vector<std::uint8_t> ImageDescriptors(const std::string& path, const OrbOptions& options) {
  return ExtractOrbFromFile(path, options).descriptors;
}

Frame ImageFrame(const std::string& path, const OrbOptions& options) {
  ImageFeatures features = ExtractOrbFromFile(path, options);
  Frame frame;
  frame.descriptors = std::move(features.descriptors);
  frame.keypoints = std::move(features.keypoints);
  return frame;
}

}  // namespace hbrb::client
