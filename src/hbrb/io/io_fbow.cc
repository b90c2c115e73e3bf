// FBoW vocabulary (.fbow) reader.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "hbrb/core/dbow2_order.h"
#include "hbrb/io/io.h"
#include "hbrb/io/io_internal.h"

namespace hbrb {
namespace {

constexpr std::uint64_t kFbowMagic = 55824124ull;
constexpr std::size_t kParamsOffset = 8;
constexpr std::size_t kParamsSize = 120;
constexpr std::size_t kBlocksOffset = kParamsOffset + kParamsSize;
constexpr std::uint32_t kLeafBit = 0x80000000u;
// Bytes of a block before its descriptors: u16 N, u16 unused, u32 parent.
constexpr std::uint64_t kBlockHeaderSize = 8;

// Stores a value little-endian at `p` (the host is little-endian; bytes.h).
template <typename T>
void Store(T value, std::uint8_t* p) {
  std::memcpy(p, &value, sizeof(T));
}

// FBoW's trainer gives a leaf made from a node of at most k descriptors the
// index of its feature as word id, so stored ids need not be 0..W-1. Such
// files are read with the leaves renumbered in ascending order of their
// stored ids (ties in reading order); files whose ids are 0..W-1 keep them.
void RenumberWordsIfNeeded(TreeSpec* spec) {
  std::vector<std::size_t> leaves;
  for (std::size_t i = 0; i < spec->nodes.size(); ++i) {
    if (spec->nodes[i].is_leaf) leaves.push_back(i);
  }
  std::vector<std::uint8_t> seen(leaves.size(), 0);
  bool permutation = true;
  for (std::size_t i : leaves) {
    const WordId word = spec->nodes[i].word;
    if (word >= leaves.size() || seen[word]) {
      permutation = false;
      break;
    }
    seen[word] = 1;
  }
  if (permutation) return;
  std::stable_sort(leaves.begin(), leaves.end(), [&](std::size_t a, std::size_t b) {
    return spec->nodes[a].word < spec->nodes[b].word;
  });
  for (std::size_t rank = 0; rank < leaves.size(); ++rank) {
    spec->nodes[leaves[rank]].word = static_cast<WordId>(rank);
  }
}

}  // namespace

TreeSpec ReadFbow(const std::uint8_t* data, std::size_t size, const std::string& source) {
  ByteReader reader(data, size, source);
  if (reader.U64("magic") != kFbowMagic) ThrowCorruptAt(source, 0, "not an FBoW file (magic)");
  reader.Require(kParamsSize, "parameter block");
  const std::uint8_t* params = data + kParamsOffset;
  auto u32_at = [&](std::size_t offset) {
    return LoadLittleEndian<std::uint32_t>(params + offset);
  };
  auto u64_at = [&](std::size_t offset) {
    return LoadLittleEndian<std::uint64_t>(params + offset);
  };
  const std::uint64_t nblocks = u32_at(56);
  const std::uint64_t desc_wp = u64_at(64);
  const std::uint64_t block_wp = u64_at(72);
  const std::uint64_t feature_off = u64_at(80);
  const std::uint64_t child_off = u64_at(88);
  const std::uint64_t total_size = u64_at(96);
  const std::int32_t desc_type = static_cast<std::int32_t>(u32_at(104));
  const std::int32_t desc_size = static_cast<std::int32_t>(u32_at(108));
  const std::uint64_t k = u32_at(112);
  auto field_error = [&](std::size_t field, const std::string& what) {
    ThrowCorruptAt(source, kParamsOffset + field, what);
  };
  if (desc_type != 0 || desc_size != static_cast<std::int32_t>(kDescriptorBytes)) {
    throw Error(ErrorCode::kUnsupported,
                source + ": offset " + std::to_string(kParamsOffset + 104) +
                    ": descriptors of OpenCV type " + std::to_string(desc_type) + " and " +
                    std::to_string(desc_size) +
                    " bytes; only 32-byte ORB descriptors (type 0) are supported");
  }
  if (k < 1 || k > static_cast<std::uint64_t>(kMaxBranching)) {
    field_error(112,
                "k is " + std::to_string(k) + ", expected 1.." + std::to_string(kMaxBranching));
  }
  if (nblocks == 0) field_error(56, "no blocks (the root is block 0)");
  if (desc_wp < kDescriptorBytes || desc_wp > (1u << 16)) {
    field_error(64, "descriptor stride " + std::to_string(desc_wp) + " out of range");
  }
  if (feature_off < kBlockHeaderSize || feature_off > (1u << 20)) {
    field_error(80, "descriptor offset " + std::to_string(feature_off) + " out of range");
  }
  if (child_off < feature_off + k * desc_wp || child_off > (1u << 24)) {
    field_error(88, "children offset " + std::to_string(child_off) +
                        " overlaps the descriptors or is out of range");
  }
  if (block_wp < child_off + k * 8 || block_wp > (1u << 26)) {
    field_error(72, "block size " + std::to_string(block_wp) + " too small for " +
                        std::to_string(k) + " children or out of range");
  }
  if (total_size / block_wp < nblocks) {
    field_error(96, "total size " + std::to_string(total_size) + " smaller than " +
                        std::to_string(nblocks) + " blocks of " + std::to_string(block_wp) +
                        " bytes");
  }
  if (size - kBlocksOffset < total_size) {
    ThrowCorruptAt(source, size,
                   "file truncated: " + std::to_string(total_size) + " bytes of blocks expected, " +
                       std::to_string(size - kBlocksOffset) + " present");
  }
  if (size - kBlocksOffset > total_size) {
    ThrowCorruptAt(source, kBlocksOffset + total_size,
                   std::to_string(size - kBlocksOffset - total_size) + " bytes after the blocks");
  }

  const std::uint8_t* blocks = data + kBlocksOffset;
  TreeSpec spec;
  spec.k = static_cast<int>(k);
  spec.L = 1;
  spec.scoring = ScoringType::kL1;
  spec.weighting = WeightingType::kTfIdf;
  // Blocks are read breadth first with provisional ids (order of reading),
  // then numbered as DBoW2 numbers them.
  struct Pending {
    std::uint32_t block;
    NodeId node;
    int depth;
  };
  std::vector<std::uint8_t> seen(nblocks, 0);
  std::vector<Pending> queue = {{0, 0, 0}};
  seen[0] = 1;
  int max_depth = 0;
  for (std::size_t head = 0; head < queue.size(); ++head) {
    const Pending current = queue[head];
    const std::uint64_t block_offset = std::uint64_t{current.block} * block_wp;
    const std::uint8_t* block = blocks + block_offset;
    const std::uint64_t n = LoadLittleEndian<std::uint16_t>(block);
    if (n == 0 || n > k) {
      ThrowCorruptAt(source, kBlocksOffset + block_offset,
                     "block " + std::to_string(current.block) + " has " + std::to_string(n) +
                         " children, expected 1.." + std::to_string(k));
    }
    if (current.depth + 1 > kMaxDepth) {
      ThrowCorruptAt(source, kBlocksOffset + block_offset,
                     "tree deeper than " + std::to_string(kMaxDepth) + " levels");
    }
    for (std::uint64_t i = 0; i < n; ++i) {
      const std::uint64_t child_at = block_offset + child_off + i * 8;
      const std::uint32_t ref = LoadLittleEndian<std::uint32_t>(blocks + child_at);
      float weight;
      std::memcpy(&weight, blocks + child_at + 4, sizeof(weight));
      if (!std::isfinite(weight)) {
        ThrowCorruptAt(source, kBlocksOffset + child_at + 4, "weight is not a finite number");
      }
      NodeRecord node;
      node.id = static_cast<NodeId>(spec.nodes.size() + 1);
      node.parent = current.node;
      const std::uint8_t* descriptor = blocks + block_offset + feature_off + i * desc_wp;
      std::copy(descriptor, descriptor + kDescriptorBytes, node.descriptor.begin());
      if (ref & kLeafBit) {
        node.is_leaf = true;
        node.word = ref & ~kLeafBit;
        node.weight = weight;
      } else {
        if (ref >= nblocks || seen[ref]) {
          ThrowCorruptAt(source, kBlocksOffset + child_at,
                         "child block " + std::to_string(ref) +
                             (ref >= nblocks ? " does not exist" : " is referenced twice"));
        }
        seen[ref] = 1;
        queue.push_back({ref, node.id, current.depth + 1});
      }
      max_depth = std::max(max_depth, current.depth + 1);
      spec.nodes.push_back(node);
    }
  }
  for (std::uint64_t b = 0; b < nblocks; ++b) {
    if (!seen[b]) {
      ThrowCorruptAt(source, kBlocksOffset + b * block_wp,
                     "block " + std::to_string(b) + " is not reachable from the root");
    }
  }
  spec.L = max_depth;
  RenumberWordsIfNeeded(&spec);
  NumberNodesInDbow2Order(&spec);
  return spec;
}

std::vector<std::uint8_t> WriteFbow(const Vocabulary& vocabulary) {
  TreeSpec spec = vocabulary.ToSpec();
  if (spec.scoring != ScoringType::kL1 || spec.weighting != WeightingType::kTfIdf) {
    throw Error(ErrorCode::kInvalidArgument,
                std::string("FBoW format: the tree scores ") + ScoringName(spec.scoring) +
                    " with " + WeightingName(spec.weighting) +
                    " weighting; FBoW files keep neither and FBoW scores L1 with TF-IDF "
                    "(write yaml or dbow3 instead)");
  }
  if (!io_internal::IsInDbow2Order(spec)) NumberNodesInDbow2Order(&spec);
  const io_internal::TreeChildren tree = io_internal::ChildrenOf(spec);
  // Blocks breadth first: block_node[b] is the node id of block b.
  std::vector<NodeId> block_node = {0};
  std::vector<std::uint32_t> depth(spec.nodes.size() + 1, 0);
  std::uint64_t k = static_cast<std::uint64_t>(std::max(spec.k, 1));
  int deepest = 0;
  for (std::size_t b = 0; b < block_node.size(); ++b) {
    const NodeId owner = block_node[b];
    k = std::max<std::uint64_t>(k, tree.begin[owner + 1] - tree.begin[owner]);
    for (std::uint32_t c = tree.begin[owner]; c < tree.begin[owner + 1]; ++c) {
      const NodeRecord& node = spec.nodes[tree.index[c]];
      depth[node.id] = depth[owner] + 1;
      deepest = std::max(deepest, static_cast<int>(depth[node.id]));
      if (!node.is_leaf) block_node.push_back(node.id);
    }
  }
  if (k > static_cast<std::uint64_t>(kMaxBranching)) {
    throw Error(ErrorCode::kInvalidArgument, "FBoW format: a node has " + std::to_string(k) +
                                                 " children, more than " +
                                                 std::to_string(kMaxBranching));
  }
  if (deepest != spec.L) {
    throw Error(ErrorCode::kInvalidArgument,
                "FBoW format: L is " + std::to_string(spec.L) + " but the deepest leaf is at " +
                    std::to_string(deepest) +
                    "; FBoW files keep no L (a reader takes the deepest leaf), so the tree "
                    "would change (write yaml or dbow3 instead)");
  }
  const std::uint64_t desc_wp = kDescriptorBytes;
  const std::uint64_t feature_off = kBlockHeaderSize;
  const std::uint64_t child_off = feature_off + k * desc_wp;
  const std::uint64_t block_wp = child_off + k * 8;
  const std::uint64_t total_size = block_node.size() * block_wp;
  std::vector<std::uint8_t> out(kBlocksOffset + total_size, 0);
  Store<std::uint64_t>(kFbowMagic, out.data());
  std::uint8_t* params = out.data() + kParamsOffset;
  std::memcpy(params, "orb", 3);         // Descriptor name, NUL-padded to 50 bytes.
  Store<std::uint32_t>(8, params + 52);  // Alignment.
  Store<std::uint32_t>(static_cast<std::uint32_t>(block_node.size()), params + 56);
  Store<std::uint64_t>(desc_wp, params + 64);
  Store<std::uint64_t>(block_wp, params + 72);
  Store<std::uint64_t>(feature_off, params + 80);
  Store<std::uint64_t>(child_off, params + 88);
  Store<std::uint64_t>(total_size, params + 96);
  Store<std::uint32_t>(0, params + 104);  // CV_8UC1.
  Store<std::uint32_t>(static_cast<std::uint32_t>(kDescriptorBytes), params + 108);
  Store<std::uint32_t>(static_cast<std::uint32_t>(k), params + 112);
  std::uint32_t next_block = 1;
  for (std::size_t b = 0; b < block_node.size(); ++b) {
    const NodeId owner = block_node[b];
    std::uint8_t* block = out.data() + kBlocksOffset + b * block_wp;
    const std::uint32_t n = tree.begin[owner + 1] - tree.begin[owner];
    Store<std::uint16_t>(static_cast<std::uint16_t>(n), block);
    Store<std::uint32_t>(owner, block + 4);  // Parent: the block's own node id.
    for (std::uint32_t i = 0; i < n; ++i) {
      const NodeRecord& node = spec.nodes[tree.index[tree.begin[owner] + i]];
      std::memcpy(block + feature_off + i * desc_wp, node.descriptor.data(), kDescriptorBytes);
      std::uint8_t* child = block + child_off + i * 8;
      if (node.is_leaf) {
        Store<std::uint32_t>(kLeafBit | node.word, child);
        const float weight = static_cast<float>(node.weight);
        std::memcpy(child + 4, &weight, sizeof(weight));
      } else {
        Store<std::uint32_t>(next_block++, child);
      }
    }
  }
  return out;
}

}  // namespace hbrb
