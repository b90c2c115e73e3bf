// Word repeatability on real viewpoint changes: image sequences in the
// HPatches / Oxford layout (images 1..N of one planar scene and the
// homographies from image 1 to each other image), true keypoint
// correspondences given by the homographies, and how often their descriptors
// fall in the same word (at the leaves and one and two levels up) against how
// often random pairs do.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "hbrb/core/vocabulary.h"
#include "hbrb/features/features.h"

namespace hbrb {

// A row-major 3x3 homography mapping image 1 pixels (x, y, 1) to image k.
using Homography = std::array<double, 9>;

// Homography files larger than this are refused before reading.
inline constexpr std::size_t kMaxHomographyFileBytes = 64 * 1024;

// Parses a homography file: exactly 9 finite decimal numbers separated by
// white space (HPatches `H_1_k`, Oxford `H1tokp`). Throws Error (kCorrupt)
// naming `source` and the line at fault, also for a singular matrix.
Homography ParseHomography(const std::string& text, const std::string& source);
// Reads and parses a homography file. Throws Error (kNotFound, kIo,
// kResourceExhausted above kMaxHomographyFileBytes, kCorrupt) naming the file.
Homography ReadHomography(const std::string& path);

// Where h maps (x, y); false when the point maps to or behind infinity. `scale`
// (if not null) receives the local linear scale sqrt(|det J|) of the mapping
// at (x, y), J being its Jacobian.
bool MapPoint(const Homography& h, double x, double y, double* mapped_x, double* mapped_y,
              double* scale = nullptr);

// One image k >= 2 of a sequence and the homography image 1 -> k.
struct HomographyView {
  int index = 0;                // k.
  std::string image;            // Its image file.
  std::string homography_file;  // The file h was read from.
  Homography h{};
};

struct HomographySequence {
  std::string folder;                 // As given.
  std::string name;                   // The folder's name.
  std::string reference;              // Image 1.
  std::vector<HomographyView> views;  // Images 2.. in increasing k.
};

// Reads a sequence folder: images named k or imgk (k = 1, 2, ...; any
// extension of kImageExtensionList), image 1 the reference, and for every
// other image k a homography file `H_1_k` or `H1to{k}p` in the folder. Throws
// Error naming the folder or file and what to do: kNotFound for a missing
// folder, a missing image 1 or a missing homography file, kInvalidArgument
// for fewer than 2 images or two images with the same k, and the errors of
// ReadHomography.
HomographySequence ReadHomographySequence(const std::string& folder);

struct HomographyEvalOptions {
  OrbOptions orb;             // Features of every image.
  int threads = 0;            // Extraction threads; 0 = all.
  std::uint64_t seed = 1;     // Seed of the random pairs.
  double match_radius = 2.5;  // Pixels (0.1..1000) within which a keypoint may correspond.
  // Scale rule: keypoints a (image 1) and b (image k) may correspond when
  // size(b) / (size(a) * s) lies in [1 / r, r], s being the homography's local
  // scale sqrt(|det J|) at a and r = ScaleRatio(). 0 (the default) follows the
  // pyramid: r = 1.25 x orb.scale_factor, one level of detection either way
  // with a quarter of slack (1.5 at ORB's 1.2); otherwise 1..100.
  double max_scale_ratio = 0;
  // Random pairs (a keypoint of image 1, a keypoint of image k) per sequence,
  // shared equally among its views (at least one each).
  std::size_t random_pairs = 100000;

  // The r of the scale rule: max_scale_ratio, or 1.25 x orb.scale_factor
  // when it is 0.
  double ScaleRatio() const;

  // Throws Error (kInvalidArgument) naming the field out of range.
  void Check() const;
};

// True correspondences between keypoints a of image 1 and b of an image of
// width x height pixels related by h: the mapped keypoint of a lies inside the
// image, b is the nearest scale-consistent keypoint of image k within
// match_radius of it, and a is the nearest scale-consistent keypoint whose
// mapping lies within match_radius of b (mutual nearest; ties go to the lower
// index). Pairs (index in a, index in b), sorted by the first.
std::vector<std::pair<std::uint32_t, std::uint32_t>> MatchUnderHomography(
    const std::vector<Keypoint>& a, const std::vector<Keypoint>& b, const Homography& h, int width,
    int height, const HomographyEvalOptions& options);

// The features and pairs of one view (image 1 against image k).
struct HomographyViewSet {
  int index = 0;                                                      // k.
  ImageFeatures features;                                             // Of image k.
  std::vector<std::pair<std::uint32_t, std::uint32_t>> true_pairs;    // (image 1, image k).
  std::vector<std::pair<std::uint32_t, std::uint32_t>> random_pairs;  // (image 1, image k).
};

// Everything about a sequence that does not depend on a vocabulary.
struct HomographySequenceSet {
  std::string name;                      // HomographySequence::name.
  std::string folder;                    // HomographySequence::folder.
  ImageFeatures reference;               // Of image 1.
  std::vector<HomographyViewSet> views;  // Images 2.. in increasing k.
};

// Extracts every image of the sequences and finds their true and random
// pairs. Throws Error (kCorrupt) naming an unreadable image.
std::vector<HomographySequenceSet> PrepareHomographySets(
    const std::vector<HomographySequence>& sequences, const HomographyEvalOptions& options);

// The levels measured: the leaves, one and two levels up.
inline constexpr int kHomographyLevels = 3;

// Counts of pairs whose two descriptors reach the same node, per level
// (index = levels above the leaves); a level that would be the root or above
// (vocabularies with L <= index) is not measured.
struct WordAgreement {
  std::size_t true_pairs = 0;                                // True correspondences.
  std::size_t random_pairs = 0;                              // Random pairs.
  std::array<std::size_t, kHomographyLevels> same_true{};    // True pairs in the same node.
  std::array<std::size_t, kHomographyLevels> same_random{};  // Random pairs in the same node.
  int levels = 0;  // Levels measured: min(kHomographyLevels, L).

  void Add(const WordAgreement& other);
  // same_true[level] / true_pairs, nullopt when not measured or no pair.
  std::optional<double> repeatability(int level) const;
  // same_random[level] / random_pairs, nullopt when not measured or no pair.
  std::optional<double> collision(int level) const;
};

struct HomographyViewResult {
  int index = 0;              // k.
  std::size_t keypoints = 0;  // Of image k.
  WordAgreement agreement;    // Image 1 against image k.
};

struct HomographySequenceResult {
  std::string name;                         // The sequence's name.
  std::size_t reference_keypoints = 0;      // Of image 1.
  std::vector<HomographyViewResult> views;  // Images 2.. in increasing k.
  WordAgreement total;                      // Pooled over the views.
};

struct HomographyEvalResult {
  int L = 0;                                        // The vocabulary's depth.
  std::vector<HomographySequenceResult> sequences;  // In the order given.
  WordAgreement total;                              // Pooled over every view of every sequence.
};

// Quantises every keypoint and counts the pairs in the same word or node.
HomographyEvalResult EvaluateHomographies(const Vocabulary& vocabulary,
                                          const std::vector<HomographySequenceSet>& sets);

}  // namespace hbrb
