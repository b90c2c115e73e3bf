// ORB features from images (OpenCV underneath), image lists, and whole
// training sets extracted in parallel.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "hbrb/train/train.h"
#include "hbrb/util/image_list.h"  // ListImages, for the callers of ExtractTrainingSet.

namespace hbrb {

// The parameters of cv::ORB::create, with the defaults the HBRB reference used,
// plus a keypoint distribution in the style of ORB-SLAM's extractor.
struct OrbOptions {
  int max_features = 1000;    // Keypoints kept per image (nfeatures).
  float scale_factor = 1.2f;  // Pyramid decimation ratio (> 1).
  int levels = 8;             // Pyramid levels.
  int edge_threshold = 31;    // Border in pixels where no keypoint is detected.
  int first_level = 0;        // Pyramid level of the source image.
  int wta_k = 2;              // Points compared per descriptor element (2 gives ORB bits).
  bool harris_score = true;   // Rank keypoints by Harris score (else FAST score).
  int patch_size = 31;        // Size of the oriented BRIEF patch.
  int fast_threshold = 20;    // FAST threshold (the initial one when distributing).
  // ORB-SLAM-style extraction: features per level by the scale factor, FAST in
  // a grid of cells per level (falling back to min_fast_threshold in cells
  // without corners), a quadtree keeping the strongest keypoint per node.
  bool distribute = false;
  int min_fast_threshold = 7;  // FAST threshold for cells with no corner at fast_threshold.
  int cell_size = 30;          // Grid cell size in pixels when distributing.
  // Enlarge the image by this factor before extracting (1 = as it is): small
  // images (160x120 corridor cameras) give several times more keypoints at 2.
  // Keypoints are reported in the coordinates of the image as given.
  double upscale = 1.0;

  // Throws Error (kInvalidArgument) naming the first field out of range:
  // max_features 1..2^20, scale_factor (1, 16], levels 1..32, edge_threshold
  // 0..65536, first_level 0..32, wta_k 2..4, patch_size 2..65536,
  // fast_threshold and min_fast_threshold 0..255, cell_size 8..65536, upscale
  // 1..8. The command-line flags (orb_flags.h) take the same ranges.
  void Check() const;
};

// A keypoint in the coordinates of the source image.
struct Keypoint {
  float x = 0;         // Column, pixels.
  float y = 0;         // Row, pixels.
  float size = 0;      // Diameter of the patch, source pixels.
  float angle = 0;     // Orientation, degrees.
  float response = 0;  // Detector response.
  int octave = 0;      // Pyramid level.
};

struct ImageFeatures {
  std::vector<Keypoint> keypoints;        // One per descriptor.
  std::vector<std::uint8_t> descriptors;  // keypoints.size() x 32 packed bytes.
  int width = 0;                          // Of the image as given (before any upscale).
  int height = 0;
};

// Extracts ORB from an 8-bit grayscale image (rows of `stride` bytes),
// enlarged first by options.upscale.
ImageFeatures ExtractOrb(const std::uint8_t* gray, int width, int height, std::size_t stride,
                         const OrbOptions& options);
// Reads an image of any format OpenCV decodes, converts it to grayscale and
// extracts ORB. Throws Error (kNotFound, kCorrupt) naming the file.
ImageFeatures ExtractOrbFromFile(const std::string& path, const OrbOptions& options);

struct ExtractionReport {
  std::size_t images_listed = 0;            // Paths given.
  std::size_t images_used = 0;              // Images that gave descriptors.
  std::size_t images_without_features = 0;  // Readable images that gave none.
  std::vector<std::string> skipped;         // "path: reason" of each unreadable image.
  std::size_t descriptors = 0;              // Descriptors extracted.
  double seconds = 0;                       // Wall time.
};

// Extracts every image on `threads` threads (0: all), keeping the input order.
// Unreadable images are skipped and listed in the report. `progress` (if set)
// receives (images done, images total) from the calling thread's tasks, never
// concurrently.
TrainingSet ExtractTrainingSet(const std::vector<std::string>& paths, const OrbOptions& options,
                               int threads, ExtractionReport* report,
                               const std::function<void(std::size_t, std::size_t)>& progress = {});

}  // namespace hbrb
