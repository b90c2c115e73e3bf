// OpenCV adapters: descriptors held in a cv::Mat (CV_8UC1, N x 32), as
// cv::ORB and ORB-SLAM produce them.
#pragma once

#include <cstdint>
#include <opencv2/core/mat.hpp>
#include <vector>

#include "hbrb/core/types.h"
#include "hbrb/core/vocabulary.h"

namespace hbrb {

// Packs the rows of `descriptors` into contiguous N x 32 bytes. Throws Error
// (kInvalidArgument) naming the type and shape unless it is CV_8UC1 with 32
// columns (an empty matrix gives no descriptors).
std::vector<std::uint8_t> PackDescriptors(const cv::Mat& descriptors);

// Vocabulary::Transform on a cv::Mat of descriptors.
void Transform(const Vocabulary& vocabulary, const cv::Mat& descriptors, BowVector* bow,
               FeatureVector* fv = nullptr, int levelsup = 0);

}  // namespace hbrb
