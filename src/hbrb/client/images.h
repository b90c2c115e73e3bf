// Images to descriptors for the command-line client. Folders are listed by
// hbrb::ListImages (hbrb/util/image_list.h), as hbrb_train lists them.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "hbrb/features/features.h"
#include "hbrb/loops/loop_detector.h"

namespace hbrb::client {

// How the client extracts ORB from an image.
struct ImageOptions {
  OrbOptions orb;  // The extractor's parameters (defaults: hbrb_train's).
  // Enlarge the image by this factor before extracting (1 = as it is): small
  // images (160x120 corridor cameras) give several times more keypoints at 2.
  // Keypoints are reported in the coordinates of the image as read.
  double upscale = 1.0;

  // Throws Error (kInvalidArgument) naming the field: max_features outside 1
  // to 2^20, scale_factor outside (1, 4], levels outside 1 to 32,
  // fast_threshold outside 1 to 255, min_fast_threshold outside 1 to
  // fast_threshold, upscale outside 1 to 8.
  void Check() const;
};

// ORB descriptors of an image, packed N x 32. Throws Error (kNotFound /
// kCorrupt) naming the file.
std::vector<std::uint8_t> ImageDescriptors(const std::string& path,
                                           const ImageOptions& options = {});

// The loop-detection frame of an image: the same ORB extraction as
// ImageDescriptors, with the keypoints; no time stamp.
Frame ImageFrame(const std::string& path, const ImageOptions& options = {});

}  // namespace hbrb::client
