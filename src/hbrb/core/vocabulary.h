// The vocabulary tree: immutable, two flat blocks of memory, shared by any
// number of threads without locks.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "hbrb/core/types.h"
#include "hbrb/util/aligned_buffer.h"
#include "hbrb/util/simd.h"

namespace hbrb {

// One node of a tree as files describe it (every node but the root).
struct NodeRecord {
  NodeId id = 0;            // Node id in DBoW2 numbering; >= 1 (0 is the root).
  NodeId parent = 0;        // Id of the parent node; 0 for children of the root.
  Descriptor descriptor{};  // The node's binary centroid.
  double weight = 0;        // Word weight (idf); 0 for internal nodes.
  bool is_leaf = false;     // True for the leaves, which are the words.
  WordId word = 0;          // Word id; meaningful for leaves only.
};

// A whole tree in file terms. Readers produce it, writers and the trainer
// consume it. Siblings keep the order in which they appear in `nodes`: at
// query time a Hamming tie goes to the first sibling.
struct TreeSpec {
  int k = 10;                                       // Branching factor.
  int L = 6;                                        // Depth (levels below the root).
  ScoringType scoring = ScoringType::kL1;           // Scoring type.
  WeightingType weighting = WeightingType::kTfIdf;  // Weighting type.
  std::vector<NodeRecord> nodes;                    // Every node but the root.
};

// Gives the leaves word ids 0, 1, 2, ... in the order they appear in
// spec->nodes, as the ORB-SLAM loaders do.
void AssignWordIdsInFileOrder(TreeSpec* spec);

// Per-depth statistics of a vocabulary, for hbrb_inspect and Info.
struct TreeStats {
  std::vector<std::size_t> nodes_at_depth;  // Index d: nodes at depth d (root = 0).
  std::vector<std::size_t> words_at_depth;  // Index d: leaves at depth d.
  std::size_t dead_words = 0;               // Words whose weight is 0.
};

// The memory a descent walks. Both give identical results.
enum class Descent {
  // The descent records built at load (the default): per level one run of
  // lines holding the children's descriptors and where each child's own
  // record is, so one dependent miss per level.
  kRecords,
  // The sections of the native file: a block record, then the children's
  // descriptors and refs, so two dependent misses per level. The descent the
  // records replaced, with its kernels (at AVX-512, two children per register
  // for any number of children), kept as the benchmarks' baseline and the
  // tests' second descent.
  kSections,
};

// A loaded or trained vocabulary tree.
//
// Layout: internal nodes are "blocks" numbered breadth first (block 0 is the
// root); the children of one block occupy a contiguous run of "slots". Two
// 64-byte aligned buffers hold the tree: the native file's sections but its
// descriptors (blocks, node ids, refs, weights), and the descent records, one
// per block, of the children's descriptors and where each child's own record
// is (docs/algorithms.md, section 1). A descent reads one record per level;
// NativeImage() puts the file back together from both.
class Vocabulary {
 public:
  // Builds the flat tree from a spec. Throws Error (kCorrupt) naming `source`
  // and the offending node when the spec is not a valid tree: duplicate or
  // missing ids, a cycle, a leaf with children, an internal node without
  // children, word ids that are not exactly 0..W-1, depth beyond L.
  static std::shared_ptr<const Vocabulary> FromSpec(const TreeSpec& spec,
                                                    const std::string& source);

  // Parses a whole native file held in memory (see docs/formats.md,
  // section 2), adopting the buffer without copying. Throws Error (kCorrupt)
  // naming `source` and the offset or field on any inconsistency: wrong magic
  // or version, truncation, checksum mismatch, a structure that is not a tree.
  static std::shared_ptr<const Vocabulary> FromNativeImage(AlignedBuffer file,
                                                           const std::string& source);

  ~Vocabulary();
  Vocabulary(const Vocabulary&) = delete;
  Vocabulary& operator=(const Vocabulary&) = delete;

  int k() const;
  int L() const;
  ScoringType scoring() const;
  WeightingType weighting() const;
  std::size_t num_nodes() const;  // Including the root.
  std::size_t num_words() const;
  double word_weight(WordId word) const;  // Throws for an id out of range.
  const double* word_weights() const;     // All num_words() weights, by word id.
  // The vocabulary's identity (docs/formats.md, section 2.6): a CRC-32C over
  // what decides word ids, feature-vector nodes and BoW values (tree
  // structure and sibling order, descriptors, node and word ids, weights
  // rounded to binary32, L, scoring, weighting). Equal for the same tree read
  // from any format that stores it; place databases record it.
  std::uint32_t checksum() const;
  // Bytes held by the tree itself.
  std::size_t memory_bytes() const;
  TreeStats Stats() const;

  // Reconstructs the spec (nodes in id order), for writers and conversion.
  TreeSpec ToSpec() const;

  // Quantises n packed descriptors (n x 32 bytes) to their words by Hamming
  // descent, ties to the first sibling. When `fv_nodes` is not null it
  // receives, per descriptor, the id of the node at depth L - levelsup on its
  // path (the root when levelsup >= L; the leaf itself when the leaf is
  // shallower than that depth). This is the batched fast path; every SIMD
  // level gives identical results.
  void Quantize(const std::uint8_t* descriptors, std::size_t n, WordId* words,
                NodeId* fv_nodes = nullptr, int levelsup = 0, SimdLevel level = SimdLevel::kBest,
                Descent descent = Descent::kRecords) const;

  // DBoW2 transform of one image's n descriptors: accumulates word weights
  // (TF, TF-IDF: once per feature; IDF, BINARY: once per word), drops words of
  // weight 0, normalises by the scoring type's norm. `fv` (optional) receives
  // the features grouped by the node at `levelsup` levels above the leaves.
  // Features are numbered in 32 bits: more than 2^32 - 1 descriptors throw
  // Error (kInvalidArgument).
  void Transform(const std::uint8_t* descriptors, std::size_t n, BowVector* bow,
                 FeatureVector* fv = nullptr, int levelsup = 0, SimdLevel level = SimdLevel::kBest,
                 Descent descent = Descent::kRecords) const;

  // Transform of many images in one call (the server's batch path): results
  // identical to one Transform per image. `fvs` may be null.
  struct DescriptorSpan {
    const std::uint8_t* data = nullptr;  // count x 32 packed bytes.
    std::size_t count = 0;               // Number of descriptors.
  };
  void TransformBatch(const std::vector<DescriptorSpan>& images, std::vector<BowVector>* bows,
                      std::vector<FeatureVector>* fvs = nullptr, int levelsup = 0,
                      SimdLevel level = SimdLevel::kBest) const;

  // The complete native file image (header and payload), for the writer.
  std::vector<std::uint8_t> NativeImage() const;

  class Impl;

 private:
  explicit Vocabulary(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

using VocabularyPtr = std::shared_ptr<const Vocabulary>;

// Builds a bag-of-words vector from already quantised words: the second half of
// Transform, exposed so that callers holding word ids (the trainer, the
// database) apply exactly the same rules.
void BuildBowVector(const Vocabulary& vocabulary, const WordId* words, std::size_t n,
                    BowVector* bow);

}  // namespace hbrb
