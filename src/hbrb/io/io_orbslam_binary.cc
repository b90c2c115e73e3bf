// ORB-SLAM binary vocabulary (ORB_SLAM2 PR #21, the HBRB reference's .bin):
// reader, writer, and the node order both ORB-SLAM formats need.
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "hbrb/core/dbow2_order.h"
#include "hbrb/io/io.h"
#include "hbrb/io/io_internal.h"

namespace hbrb {
namespace {

constexpr std::uint32_t kRecordSize = 41;
constexpr std::size_t kHeaderSize = 24;

}  // namespace

bool IsOrbSlamOrdered(const TreeSpec& spec) {
  WordId next_word = 0;
  for (std::size_t i = 0; i < spec.nodes.size(); ++i) {
    const NodeRecord& node = spec.nodes[i];
    if (node.id != i + 1 || node.parent >= node.id) return false;
    if (node.is_leaf && node.word != next_word++) return false;
  }
  return true;
}

TreeSpec OrderForOrbSlam(const TreeSpec& spec) {
  if (IsOrbSlamOrdered(spec)) return spec;
  TreeSpec out = spec;
  NumberNodesInDbow2Order(&out);
  WordId next_word = 0;
  for (NodeRecord& record : out.nodes) {
    if (record.is_leaf) record.word = next_word++;
  }
  return out;
}

TreeSpec ReadOrbSlamBinary(const std::uint8_t* data, std::size_t size, const std::string& source) {
  ByteReader reader(data, size, source);
  std::uint32_t nb_nodes = reader.U32("header (node count)");
  std::uint32_t record_size = reader.U32("header (record size)");
  if (record_size != kRecordSize) {
    ThrowCorruptAt(source, 4, "record size is " + std::to_string(record_size) + ", expected 41");
  }
  std::int32_t k = reader.I32("header (k)");
  std::int32_t L = reader.I32("header (L)");
  std::int32_t scoring = reader.I32("header (scoring type)");
  std::int32_t weighting = reader.I32("header (weighting type)");
  TreeSpec spec;
  io_internal::SetHeader(k, L, scoring, weighting, source, "offset 8", kOrbSlamMaxBranching, &spec);
  if (nb_nodes == 0) ThrowCorruptAt(source, 0, "node count is 0 (the root is counted)");
  const std::uint64_t records = nb_nodes - 1;
  const std::uint64_t expected = kHeaderSize + records * kRecordSize;
  if (size < expected) {
    std::uint64_t complete = (size - kHeaderSize) / kRecordSize;
    ThrowCorruptAt(source, kHeaderSize + complete * kRecordSize,
                   "file truncated: record " + std::to_string(complete + 1) + " of " +
                       std::to_string(records) + " incomplete (file has " + std::to_string(size) +
                       " bytes, expected " + std::to_string(expected) + ")");
  }
  if (size > expected) {
    ThrowCorruptAt(source, expected,
                   std::to_string(size - expected) + " bytes after the last of " +
                       std::to_string(records) + " records");
  }
  spec.nodes.resize(records);
  WordId next_word = 0;
  for (std::uint64_t i = 0; i < records; ++i) {
    const std::size_t offset = reader.offset();
    NodeRecord& node = spec.nodes[i];
    node.id = static_cast<NodeId>(i + 1);
    node.parent = reader.U32("record (parent id)");
    if (node.parent >= node.id) {
      ThrowCorruptAt(source, offset,
                     "parent id " + std::to_string(node.parent) + " of node " +
                         std::to_string(node.id) + " does not name an earlier node");
    }
    if (node.parent > 0 && spec.nodes[node.parent - 1].is_leaf) {
      ThrowCorruptAt(source, offset,
                     "parent " + std::to_string(node.parent) + " of node " +
                         std::to_string(node.id) + " is a leaf");
    }
    const std::uint8_t* descriptor = reader.Bytes(kDescriptorBytes, "record (descriptor)");
    std::copy(descriptor, descriptor + kDescriptorBytes, node.descriptor.begin());
    float weight = reader.F32("record (weight)");
    if (!std::isfinite(weight)) {
      ThrowCorruptAt(source, offset + 36,
                     "weight of node " + std::to_string(node.id) + " is not a finite number");
    }
    node.weight = weight;
    std::uint8_t leaf = reader.U8("record (leaf flag)");
    if (leaf > 1) {
      ThrowCorruptAt(source, offset + 40,
                     "leaf flag of node " + std::to_string(node.id) + " is " +
                         std::to_string(leaf) + ", expected 0 or 1");
    }
    node.is_leaf = leaf == 1;
    if (node.is_leaf) node.word = next_word++;
  }
  return spec;
}

std::vector<std::uint8_t> WriteOrbSlamBinary(const Vocabulary& vocabulary) {
  io_internal::CheckOrbSlamShape(vocabulary, "ORB-SLAM binary format");
  TreeSpec spec = vocabulary.ToSpec();
  if (!IsOrbSlamOrdered(spec)) spec = OrderForOrbSlam(spec);
  if (spec.nodes.size() + 1 > std::numeric_limits<std::uint32_t>::max()) {
    throw Error(ErrorCode::kInvalidArgument, "tree too large for the ORB-SLAM binary format");
  }
  ByteWriter out(kHeaderSize + spec.nodes.size() * kRecordSize);
  out.U32(static_cast<std::uint32_t>(spec.nodes.size() + 1));
  out.U32(kRecordSize);
  out.U32(static_cast<std::uint32_t>(spec.k));
  out.U32(static_cast<std::uint32_t>(spec.L));
  out.U32(static_cast<std::uint32_t>(spec.scoring));
  out.U32(static_cast<std::uint32_t>(spec.weighting));
  for (const NodeRecord& node : spec.nodes) {
    if (node.is_leaf && !(std::abs(node.weight) <= std::numeric_limits<float>::max())) {
      throw Error(ErrorCode::kInvalidArgument,
                  "word " + std::to_string(node.word) + " has weight " +
                      std::to_string(node.weight) +
                      ", beyond the 32-bit float of the ORB-SLAM binary format");
    }
    out.U32(node.parent);
    out.Bytes(node.descriptor.data(), node.descriptor.size());
    out.F32(node.is_leaf ? static_cast<float>(node.weight) : 0.0f);
    out.U8(node.is_leaf ? 1 : 0);
  }
  return out.Take();
}

}  // namespace hbrb
