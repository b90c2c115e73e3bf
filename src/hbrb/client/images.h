// Images to descriptors for the command-line client. Folders are listed by
// hbrb::ListImages (hbrb/util/image_list.h), as hbrb_train lists them.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "hbrb/loops/loop_detector.h"

namespace hbrb::client {

// ORB descriptors of an image, extracted as hbrb_train extracts them
// (hbrb::ExtractOrbFromFile, the HBRB reference settings), packed N x 32.
// Throws Error (kNotFound / kCorrupt) naming the file.
std::vector<std::uint8_t> ImageDescriptors(const std::string& path, int max_features = 1000);

// The loop-detection frame of an image: the same ORB extraction as
// ImageDescriptors, with the keypoints; no time stamp.
Frame ImageFrame(const std::string& path, int max_features = 1000);

}  // namespace hbrb::client
