#include "hbrb/features/opencv.h"

#include <cstring>
#include <string>

#include "hbrb/util/error.h"

namespace hbrb {

std::vector<std::uint8_t> PackDescriptors(const cv::Mat& descriptors) {
  if (descriptors.empty()) return {};
  if (descriptors.type() != CV_8UC1 || descriptors.cols != static_cast<int>(kDescriptorBytes) ||
      descriptors.dims != 2) {
    throw Error(ErrorCode::kInvalidArgument,
                "descriptors: expected a CV_8UC1 matrix of N x 32, got type " +
                    std::to_string(descriptors.type()) + " with " +
                    std::to_string(descriptors.rows) + " x " + std::to_string(descriptors.cols));
  }
  std::vector<std::uint8_t> packed(static_cast<std::size_t>(descriptors.rows) * kDescriptorBytes);
  if (descriptors.isContinuous()) {
    std::memcpy(packed.data(), descriptors.data, packed.size());
  } else {
    for (int r = 0; r < descriptors.rows; ++r) {
      std::memcpy(packed.data() + static_cast<std::size_t>(r) * kDescriptorBytes,
                  descriptors.ptr<std::uint8_t>(r), kDescriptorBytes);
    }
  }
  return packed;
}

void Transform(const Vocabulary& vocabulary, const cv::Mat& descriptors, BowVector* bow,
               FeatureVector* fv, int levelsup) {
  if (!descriptors.empty() && descriptors.isContinuous() && descriptors.type() == CV_8UC1 &&
      descriptors.cols == static_cast<int>(kDescriptorBytes)) {
    vocabulary.Transform(descriptors.data, static_cast<std::size_t>(descriptors.rows), bow, fv,
                         levelsup);
    return;
  }
  const std::vector<std::uint8_t> packed = PackDescriptors(descriptors);
  vocabulary.Transform(packed.data(), packed.size() / kDescriptorBytes, bow, fv, levelsup);
}

}  // namespace hbrb
