// The library's side of what the hbrb.v1 services answer: plain structs that
// the server's job manager and the public client speak, so that neither needs
// the generated messages. hbrb/rpc/convert.h maps them to and from hbrb.v1.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "hbrb/core/types.h"
#include "hbrb/io/io.h"
#include "hbrb/place/place_index.h"
#include "hbrb/train/train.h"

namespace hbrb {

// The served vocabulary and the server that serves it (Info).
struct VocabularyInfo {
  int k = 0;                                                   // Branching factor.
  int L = 0;                                                   // Depth below the root.
  std::uint64_t num_words = 0;                                 // Leaves.
  std::uint64_t num_nodes = 0;                                 // Nodes, root included.
  ScoringType scoring = ScoringType::kL1;                      // The vocabulary's scoring.
  WeightingType weighting = WeightingType::kTfIdf;             // The vocabulary's weighting.
  std::uint32_t checksum = 0;                                  // CRC-32C of the tree.
  VocabularyFormat source_format = VocabularyFormat::kNative;  // Format it was read from.
  std::string source;                         // File path, or "job:<id>" for an activated job.
  std::string server_version;                 // Version of hbrb_server.
  std::uint64_t memory_bytes = 0;             // Bytes held by the tree.
  std::uint64_t dead_words = 0;               // Words of weight 0.
  std::vector<std::uint64_t> nodes_at_depth;  // Index d: nodes at depth d.
};

// A place database as the server describes it.
struct DatabaseInfo {
  std::string name;
  std::uint64_t entries = 0;
  std::uint32_t vocabulary_checksum = 0;  // Vocabulary its vectors belong to.
  EntryId next_entry_id = 0;              // Id the next added entry will get.
  bool usable = false;                    // The served vocabulary is its vocabulary.
};

// A database of the data directory that failed recovery.
struct UnavailableDatabase {
  std::string name;
  std::string error;  // Why, naming the file at fault.
};

// A Transform result.
struct TransformResult {
  BowVector bow;                          // Bag-of-words vector.
  FeatureVector features;                 // When requested.
  std::uint32_t vocabulary_checksum = 0;  // Vocabulary that made it.
};

// One query hit.
struct QueryHit {
  EntryId entry = 0;     // Entry id.
  double score = 0;      // Score.
  double timestamp = 0;  // Entry time stamp.
  std::string metadata;  // Entry metadata (when asked for).
};

// A training job's options as submitted. Unlike hbrb::TrainOptions, "not
// given" is kept apart from every value, so that a job reports its options
// exactly as the client sent them; hbrb::server::ToTrainOptions fills in the
// defaults.
struct TrainingJobOptions {
  int k = 0;                               // Branching factor (2..255).
  int L = 0;                               // Depth (1..10).
  std::optional<Clusterer> clusterer;      // nullopt: the server's default (HBRB).
  std::uint64_t seed = 0;                  // Random seed.
  std::optional<WeightingType> weighting;  // nullopt: TF-IDF.
  std::optional<ScoringType> scoring;      // nullopt: L1.
  int max_iterations = 0;                  // 0: the trainer's default.
  std::string label;                       // Free text kept with the job.
  int threads = 0;                         // 0: the server's --train-threads.
};

enum class JobState { kQueued, kRunning, kSucceeded, kFailed, kCancelled };

inline bool IsFinal(JobState state) {
  return state == JobState::kSucceeded || state == JobState::kFailed ||
         state == JobState::kCancelled;
}

// The status of one training job.
struct TrainingJob {
  std::string id;
  JobState state = JobState::kQueued;
  double progress = 0;  // 0 to 1.
  std::string stage;    // What the trainer is doing, for display.
  std::string message;  // Error message when kFailed.
  std::uint64_t images = 0;
  std::uint64_t descriptors = 0;
  TrainingJobOptions options;             // As submitted.
  std::uint32_t vocabulary_checksum = 0;  // Of the result (kSucceeded only).
  std::uint64_t num_words = 0;            // Of the result (kSucceeded only).
  bool active = false;                    // The result is the served vocabulary.
};

}  // namespace hbrb
