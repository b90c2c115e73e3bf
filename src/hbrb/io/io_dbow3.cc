// DBoW3 binary vocabulary (.dbow3) reader, uncompressed files only.
#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "hbrb/io/io.h"
#include "hbrb/io/io_internal.h"

namespace hbrb {
namespace {

constexpr std::uint64_t kDbow3Magic = 88877711233ull;
// u32 id, u32 parent, f64 weight, i32 cols, i32 rows, i32 type.
constexpr std::size_t kRecordHeaderSize = 24;
constexpr int kCv8U = 0;

}  // namespace

TreeSpec ReadDbow3(const std::uint8_t* data, std::size_t size, const std::string& source) {
  ByteReader reader(data, size, source);
  if (reader.U64("magic") != kDbow3Magic) ThrowCorruptAt(source, 0, "not a DBoW3 file (magic)");
  const std::uint8_t compressed = reader.U8("compressed flag");
  if (compressed == 1) {
    throw Error(ErrorCode::kUnsupported, source + ": offset 8: compressed .dbow3 is not supported");
  }
  if (compressed != 0) {
    ThrowCorruptAt(source, 8,
                   "compressed flag is " + std::to_string(compressed) + ", expected 0 or 1");
  }
  const std::uint32_t nnodes = reader.U32("node count");
  if (nnodes == 0) ThrowCorruptAt(source, 9, "node count is 0 (the root is counted)");
  TreeSpec spec;
  const std::size_t header_offset = reader.offset();
  std::int32_t k = reader.I32("header (k)");
  std::int32_t L = reader.I32("header (L)");
  std::int32_t scoring = reader.I32("header (scoring type)");
  std::int32_t weighting = reader.I32("header (weighting type)");
  io_internal::SetHeader(k, L, scoring, weighting, source,
                         "offset " + std::to_string(header_offset), kMaxBranching, &spec);
  const std::uint64_t records = nnodes - 1;
  if (records * (kRecordHeaderSize + kDescriptorBytes) > reader.remaining()) {
    ThrowCorruptAt(source, size,
                   "file truncated: " + std::to_string(records) + " node records need at least " +
                       std::to_string(records * (kRecordHeaderSize + kDescriptorBytes)) +
                       " bytes, " + std::to_string(reader.remaining()) + " left");
  }
  spec.nodes.resize(records);
  // position_of[id] = index + 1 in spec.nodes.
  std::vector<std::uint32_t> position_of(nnodes, 0);
  for (std::uint64_t i = 0; i < records; ++i) {
    const std::size_t offset = reader.offset();
    NodeRecord& node = spec.nodes[i];
    node.id = reader.U32("node record (id)");
    node.parent = reader.U32("node record (parent id)");
    node.weight = reader.F64("node record (weight)");
    std::int32_t cols = reader.I32("node record (descriptor columns)");
    std::int32_t rows = reader.I32("node record (descriptor rows)");
    std::int32_t type = reader.I32("node record (descriptor type)");
    if (node.id == 0 || node.id >= nnodes) {
      ThrowCorruptAt(
          source, offset,
          "node id " + std::to_string(node.id) + " outside 1.." + std::to_string(nnodes - 1));
    }
    if (position_of[node.id] != 0) {
      ThrowCorruptAt(source, offset, "node id " + std::to_string(node.id) + " appears twice");
    }
    position_of[node.id] = static_cast<std::uint32_t>(i + 1);
    if (node.parent >= nnodes) {
      ThrowCorruptAt(
          source, offset + 4,
          "parent id " + std::to_string(node.parent) + " outside 0.." + std::to_string(nnodes - 1));
    }
    if (!std::isfinite(node.weight)) {
      ThrowCorruptAt(source, offset + 8,
                     "weight of node " + std::to_string(node.id) + " is not a finite number");
    }
    if (cols != static_cast<std::int32_t>(kDescriptorBytes) || rows != 1 || type != kCv8U) {
      throw Error(ErrorCode::kUnsupported,
                  source + ": offset " + std::to_string(offset + 16) + ": descriptor of " +
                      std::to_string(rows) + "x" + std::to_string(cols) + " OpenCV type " +
                      std::to_string(type) + "; only 1x32 ORB descriptors (type 0) are supported");
    }
    const std::uint8_t* descriptor = reader.Bytes(kDescriptorBytes, "node record (descriptor)");
    std::copy(descriptor, descriptor + kDescriptorBytes, node.descriptor.begin());
  }
  const std::size_t words_offset = reader.offset();
  const std::uint32_t nwords = reader.U32("word count");
  if (std::uint64_t{nwords} * 8 != reader.remaining()) {
    ThrowCorruptAt(source, words_offset,
                   std::to_string(nwords) + " words need " +
                       std::to_string(std::uint64_t{nwords} * 8) + " bytes, " +
                       std::to_string(reader.remaining()) + " follow");
  }
  for (std::uint32_t i = 0; i < nwords; ++i) {
    const std::size_t offset = reader.offset();
    const std::uint32_t word = reader.U32("word (id)");
    const std::uint32_t id = reader.U32("word (node id)");
    if (word >= nwords) {
      ThrowCorruptAt(
          source, offset,
          "word id " + std::to_string(word) + " outside 0.." + std::to_string(nwords - 1));
    }
    if (id == 0 || id >= nnodes || position_of[id] == 0) {
      ThrowCorruptAt(source, offset + 4,
                     "word " + std::to_string(word) + " names node " + std::to_string(id) +
                         ", which does not exist");
    }
    NodeRecord& node = spec.nodes[position_of[id] - 1];
    if (node.is_leaf) {
      ThrowCorruptAt(source, offset + 4, "node " + std::to_string(id) + " has two words");
    }
    node.is_leaf = true;
    node.word = word;
  }
  return spec;
}

}  // namespace hbrb

namespace hbrb {

std::vector<std::uint8_t> WriteDbow3(const Vocabulary& vocabulary) {
  const TreeSpec spec = vocabulary.ToSpec();
  const io_internal::TreeChildren tree = io_internal::ChildrenOf(spec);
  ByteWriter out(29 + spec.nodes.size() * (28 + kDescriptorBytes) + vocabulary.num_words() * 8);
  out.U64(kDbow3Magic);
  out.U8(0);  // Not compressed.
  out.U32(static_cast<std::uint32_t>(spec.nodes.size() + 1));
  out.I32(spec.k);
  out.I32(spec.L);
  out.I32(static_cast<std::int32_t>(spec.scoring));
  out.I32(static_cast<std::int32_t>(spec.weighting));
  // DBoW3's order: a stack of parents, each writing all its children.
  std::vector<NodeId> parents = {0};
  std::vector<NodeId> node_of_word(vocabulary.num_words(), 0);
  while (!parents.empty()) {
    const NodeId parent = parents.back();
    parents.pop_back();
    for (std::uint32_t c = tree.begin[parent]; c < tree.begin[parent + 1]; ++c) {
      const NodeRecord& node = spec.nodes[tree.index[c]];
      out.U32(node.id);
      out.U32(parent);
      out.F64(node.is_leaf ? node.weight : 0.0);
      out.I32(static_cast<std::int32_t>(kDescriptorBytes));  // cols
      out.I32(1);                                            // rows
      out.I32(kCv8U);                                        // type
      out.Bytes(node.descriptor.data(), kDescriptorBytes);
      if (node.is_leaf) {
        node_of_word[node.word] = node.id;
      } else {
        parents.push_back(node.id);
      }
    }
  }
  out.U32(static_cast<std::uint32_t>(node_of_word.size()));
  for (std::size_t word = 0; word < node_of_word.size(); ++word) {
    out.U32(static_cast<std::uint32_t>(word));
    out.U32(node_of_word[word]);
  }
  return out.Take();
}

}  // namespace hbrb
