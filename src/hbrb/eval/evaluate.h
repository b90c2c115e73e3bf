// Quality of a vocabulary on held-out images: distortion, dead words, word
// occupancy, retrieval of synthetic revisits and word repeatability of true
// keypoint correspondences.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "hbrb/core/vocabulary.h"
#include "hbrb/features/features.h"
#include "hbrb/train/train.h"

namespace hbrb {

struct EvalOptions {
  OrbOptions orb;                     // Features of the held-out images and their revisits.
  int threads = 0;                    // Worker threads; 0 = all.
  std::uint64_t seed = 1;             // Seed of the synthetic revisits and the random pairs.
  int levelsup = 4;                   // FeatureVector level (levels above the words).
  double match_radius = 2.0;          // Pixels within which warped keypoints correspond.
  std::size_t random_pairs = 100000;  // Random non-corresponding pairs for the collision rate.
  double max_rotation_degrees = 30;   // Revisit rotation drawn from +-this.
  double min_scale = 0.6;             // Revisit scale drawn from [min_scale, max_scale].
  double max_scale = 1.4;             // See min_scale.
  double perspective = 1.0;           // Projective terms drawn from +-this / (2 max(w, h)).
  double max_blur_sigma = 2.0;        // Gaussian blur sigma drawn from [0, this].
  int min_jpeg_quality = 20;          // JPEG re-compression quality drawn from [min, max].
  int max_jpeg_quality = 60;          // See min_jpeg_quality.
  double max_brightness = 40;         // Brightness offset drawn from +-this (grey levels).
  double contrast_range = 0.4;        // Contrast gain drawn from 1 +- this.
  double noise_sigma = 8;             // Gaussian pixel noise (grey levels).
};

// Everything about the held-out images that does not depend on a vocabulary.
struct EvalSet {
  TrainingSet originals;    // Descriptors of each held-out image (the database).
  TrainingSet revisits;     // Descriptors of each image's synthetic revisit (the queries).
  TrainingSet distractors;  // Extra database images no query revisits.
  // True correspondences: (index in originals, index in revisits), keypoints
  // that the known warp maps onto each other within match_radius.
  std::vector<std::pair<std::uint32_t, std::uint32_t>> true_pairs;
  // Random pairs of descriptors of different images.
  std::vector<std::pair<std::uint32_t, std::uint32_t>> random_pairs;
  double seconds = 0;  // Time taken to prepare it.
};

// Extracts the held-out images, renders one revisit of each (random
// homography, blur, JPEG, brightness and contrast, noise; fixed by the seed),
// extracts the distractors, and finds the true and random pairs. Unreadable
// images are skipped.
EvalSet PrepareEvalSet(const std::vector<std::string>& images,
                       const std::vector<std::string>& distractors, const EvalOptions& options);

struct EvalResult {
  std::size_t words = 0;              // Words of the vocabulary.
  std::size_t dead_words = 0;         // Words of weight 0.
  double mean_distortion = 0;         // Mean Hamming distance, held-out descriptor to its word.
  double occupancy_entropy_bits = 0;  // Entropy of the held-out descriptors over the words.
  double unused_word_share = 0;       // Share of words no held-out descriptor reaches.
  double recall_at_1 = 0;             // Revisits whose original ranks first.
  double recall_at_5 = 0;             // ... in the first 5.
  double recall_at_10 = 0;            // ... in the first 10.
  double mrr = 0;                     // Mean reciprocal rank of the original.
  double word_repeatability = 0;      // True pairs in the same word.
  double word_collision = 0;          // Random pairs in the same word.
  std::vector<double> level_repeatability;  // Index d-1: true pairs in the same node at depth d.
  std::vector<double> level_collision;      // Index d-1: random pairs in the same node at depth d.
  int fv_depth = 0;                         // Depth of the FeatureVector level.
  std::size_t true_pairs = 0;               // Pairs measured.
  std::size_t random_pairs = 0;             // Pairs measured.
  std::size_t queries = 0;                  // Revisits queried.
  std::size_t database = 0;                 // Database entries (originals and distractors).
  double seconds = 0;                       // Time taken.
};

EvalResult EvaluateVocabulary(const Vocabulary& vocabulary, const EvalSet& set,
                              const EvalOptions& options);

}  // namespace hbrb
