// Images to descriptors for the command-line client. Folders are listed by
// hbrb::ListImages (hbrb/util/image_list.h), as hbrb_train lists them, and
// read and extracted by hbrb::ExtractOrbFromFile, as hbrb_train extracts them.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "hbrb/features/features.h"
#include "hbrb/loops/loop_detector.h"

namespace hbrb::client {

// ORB descriptors of an image, packed N x 32. Throws Error (kNotFound /
// kCorrupt) naming the file, kInvalidArgument for options out of range.
std::vector<std::uint8_t> ImageDescriptors(const std::string& path, const OrbOptions& options = {});

// The loop-detection frame of an image: the same ORB extraction as
// ImageDescriptors, with the keypoints; no time stamp.
Frame ImageFrame(const std::string& path, const OrbOptions& options = {});

}  // namespace hbrb::client
