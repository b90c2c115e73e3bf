// Training vocabulary trees: four clusterers on one top-down tree builder.
//
// Every clusterer builds the tree level by level: the descriptors of a node are
// clustered into k groups, each group becomes a child, and the recursion goes on
// until depth L. A node holding k descriptors or fewer gets one child per
// descriptor. Node ids follow DBoW2 (children of a node contiguous, created
// depth first), words are numbered in node-id order, and the word weights are
// idf = ln(N / N_i) over the training images, computed with the query-time
// Hamming descent.
//
// The result depends only on the input, the options and the seed: any thread
// count gives a byte-identical vocabulary.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "hbrb/core/types.h"
#include "hbrb/core/vocabulary.h"
#include "hbrb/util/limits.h"
#include "hbrb/util/simd.h"

namespace hbrb {

enum class Clusterer {
  // The HBRB paper's method: real-valued k-means on the 0/1 vectors at every
  // node, children from the real assignment, every node binarised (>= 0.5)
  // only once the tree is complete.
  kHbrb,
  // DBoW2's k-majority: Hamming assignment, per-bit majority update, k-means++
  // seeding with probability proportional to D(x).
  kKMajority,
  // Real k-means per node, binarised, members regrouped by Hamming distance to
  // the binary centroids before recursing.
  kLocalBrb,
  // HBRB whose every split is polished in the binary domain until the
  // partition is the query-time Hamming assignment to the node descriptors, so
  // that each training descriptor descends at query time to the word it was
  // trained in, and no word is left without training descriptors.
  kConsistent,
};

// "hbrb", "kmajority", "local-brb", "consistent"; "unknown" for a value that
// is none of the enumerators.
const char* ClustererName(Clusterer clusterer);
// Parses a name as printed by ClustererName; throws Error (kInvalidArgument)
// whose message lists the accepted names.
Clusterer ParseClusterer(const std::string& name);

// Packed descriptors grouped by the image they came from.
struct TrainingSet {
  std::vector<std::uint8_t> descriptors;  // size() x 32 bytes, images one after another.
  std::vector<std::size_t> image_offsets{
      0};                                // Image i holds descriptors [offsets[i], offsets[i+1]).
  std::vector<std::string> image_names;  // Optional, one per image.

  std::size_t size() const { return descriptors.size() / kDescriptorBytes; }
  std::size_t num_images() const { return image_offsets.empty() ? 0 : image_offsets.size() - 1; }
  // Appends one image's n packed descriptors.
  void AddImage(const std::uint8_t* packed, std::size_t n, const std::string& name = {});
};

// Accepted ranges of TrainOptions::k and TrainOptions::L: the limits of
// hbrb/util/limits.h (labels are bytes, hence k <= 255).
inline constexpr int kTrainMinK = kMinTrainBranching;
inline constexpr int kTrainMaxK = kMaxBranching;
inline constexpr int kTrainMinL = kMinDepth;
inline constexpr int kTrainMaxL = kMaxDepth;

struct TrainOptions {
  // Branching factor, kTrainMinK..kTrainMaxK (2..255).
  int k = 10;
  // Depth of the tree, kTrainMinL..kTrainMaxL (1..10).
  int L = 6;
  // Clustering algorithm.
  Clusterer clusterer = Clusterer::kHbrb;
  // Cap on k-means / k-majority iterations per node, >= 1.
  int max_iterations = 100;
  // Real k-means stops when the largest squared centre shift is <= this; >= 0.
  double tolerance = 1e-8;
  // Real k-means also stops when an iteration lowered its objective (the sum
  // over members of the squared distance to their cluster's mean) by at most
  // this fraction of the objective, as k-means' relative `eps` in many
  // libraries; 0..1, 0 turns the test off (only `tolerance` and
  // `max_iterations` stop). kConsistent's binary polish stops by the same
  // fraction of its Hamming objective (the sum of members' distances to their
  // binary centres), or when no label changes; k-majority always runs until
  // no label changes, as DBoW2. Computed from integer bit counts, so it never
  // depends on the thread count.
  double relative_tolerance = 1e-3;
  // k-means++ candidates per centre (real k-means; OpenCV uses 3), >= 1.
  int seeding_candidates = 3;
  // Cap on the binary polishing iterations of kConsistent, >= 1.
  int polish_iterations = 100;
  // Seed of every random choice (any value).
  std::uint64_t seed = 0;
  // Worker threads, >= 0; 0 = all hardware threads.
  int threads = 0;
  // Weighting of the vocabulary.
  WeightingType weighting = WeightingType::kTfIdf;
  // Scoring of the vocabulary.
  ScoringType scoring = ScoringType::kL1;
  // Keep each descriptor's training word in the result.
  bool record_training_words = true;
  // Instruction set of the trainer's kernels. kBest is the best the CPU has
  // (lowered by HBRB_SIMD, see hbrb/util/simd.h); a level the CPU lacks is
  // lowered to one it has. Every level gives the same vocabulary.
  SimdLevel simd = SimdLevel::kBest;

  // Throws Error (kInvalidArgument) naming the first field outside its
  // accepted range, and the range.
  void Check() const;

  bool operator==(const TrainOptions&) const = default;
};

// A snapshot of a running build.
struct TrainProgress {
  std::string stage;                      // "clustering" or "weighting".
  int level = 0;                          // Depth whose nodes are being created (1..L).
  std::size_t nodes_done = 0;             // Tree nodes created so far.
  std::size_t descriptors_processed = 0;  // Descriptor-levels clustered so far.
  std::size_t descriptors_total = 0;      // Descriptor-levels to cluster (upper bound: n x L).
  double elapsed_seconds = 0;             // Since the build started.
  double remaining_seconds = -1;          // Estimate; negative while unknown.
};

struct TrainCallbacks {
  // Called now and then from a training thread, never concurrently.
  std::function<void(const TrainProgress&)> on_progress;
  // Called with the progress reports; returning false cancels the build.
  std::function<bool()> keep_going;
  // Setting it to true cancels the build (checked often).
  const std::atomic<bool>* cancel = nullptr;
  double progress_interval_seconds = 0.25;  // Minimum time between two on_progress calls.
};

struct TrainStats {
  std::size_t descriptors = 0;        // Training descriptors.
  std::size_t images = 0;             // Training images.
  std::size_t nodes = 0;              // Nodes including the root.
  std::size_t words = 0;              // Leaves.
  std::size_t dead_words = 0;         // Words no training descriptor reaches at query time.
  std::size_t zero_weight_words = 0;  // Words of weight 0 (dead, or in every image).
  std::size_t mismatched = 0;     // Descriptors whose query-time word is not their training word.
  double clustering_seconds = 0;  // Building the tree.
  double clustering_cpu_seconds = 0;  // Process CPU time (all threads) while building.
  double weighting_seconds = 0;       // Quantising the training set and setting idf.
  double total_seconds = 0;           // The whole call.
  std::size_t peak_rss_bytes = 0;     // Peak resident memory of the process at the end.
  double mean_distortion =
      0;  // Mean Hamming distance of training descriptors to their query-time word.
};

struct TrainResult {
  VocabularyPtr vocabulary;            // The trained tree.
  std::vector<WordId> training_words;  // Per descriptor (input order): the word it was trained in.
  TrainStats stats;                    // What the build measured.
};

// Trains a vocabulary. Takes the set by value so that a caller that moves it in
// lets the builder reorder it in place (no copy of the descriptors). Throws
// Error (kInvalidArgument) for bad options (see TrainOptions::Check) or a
// malformed or empty set, Error (kCancelled) when cancelled.
TrainResult TrainVocabulary(TrainingSet data, const TrainOptions& options,
                            const TrainCallbacks& callbacks = {});

// Per-bit majority of n packed descriptors as DBoW2 defines it: a bit is 1
// where count >= n/2 + n%2 (ties of an even n give 1). n = 0 gives all zeros.
Descriptor MajorityDescriptor(const std::uint8_t* packed, std::size_t n);

// Binarises a real 256-vector: bit set where value >= 0.5.
Descriptor BinarizeCentroid(const float* centroid);

// Peak resident memory of this process so far, in bytes.
std::size_t PeakResidentBytes();

}  // namespace hbrb
