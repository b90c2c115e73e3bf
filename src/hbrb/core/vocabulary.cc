#include "hbrb/core/vocabulary.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <limits>
#include <mutex>
#include <string>

#include "hbrb/core/descent_records.h"
#include "hbrb/core/kernels.h"
#include "hbrb/core/scoring.h"
#include "hbrb/core/sort_keys.h"
#include "hbrb/util/crc32c.h"
#include "hbrb/util/error.h"
#include "hbrb/util/limits.h"

static_assert(std::endian::native == std::endian::little,
              "the native vocabulary layout is little-endian");

namespace hbrb {

namespace {

constexpr std::uint32_t kNoSlot = 0xFFFFFFFFu;
using kernels::kLeafBit;  // The leaf flag of refs and of the records' links.
constexpr std::uint64_t kNativeMagic = 0x00434F5642524248ull;  // "HBRBVOC\0" as read LE.
constexpr std::uint32_t kNativeVersion = 1;
constexpr std::size_t kHeaderSize = 128;

// One internal node: its children are slots [first_slot, first_slot + count).
struct Block {
  std::uint32_t first_slot;
  std::uint32_t num_children;
  std::uint32_t owner_slot;  // Slot of the node itself; kNoSlot for the root.
  std::uint32_t depth;       // Depth of the node itself (root = 0).
};
static_assert(sizeof(Block) == 16);

// The fixed native header. All fields little-endian.
struct NativeHeader {
  std::uint64_t magic;
  std::uint32_t version;
  std::uint32_t header_size;
  std::int32_t k;
  std::int32_t L;
  std::int32_t scoring;
  std::int32_t weighting;
  std::uint32_t num_blocks;
  std::uint32_t num_slots;
  std::uint32_t num_words;
  std::uint32_t reserved0;
  std::uint64_t blocks_offset;
  std::uint64_t descriptors_offset;
  std::uint64_t node_ids_offset;
  std::uint64_t refs_offset;
  std::uint64_t weights_offset;
  std::uint64_t file_size;
  std::uint32_t payload_crc;  // CRC-32C of bytes [header_size, file_size).
  std::uint32_t header_crc;   // CRC-32C of the header bytes before this field.
  std::uint8_t reserved1[24];
};
static_assert(sizeof(NativeHeader) == kHeaderSize);
static_assert(offsetof(NativeHeader, header_crc) == 100);

std::uint64_t AlignUp(std::uint64_t value) { return (value + 63) / 64 * 64; }

// Section offsets follow from the counts alone, so a reader recomputes them
// and accepts nothing else.
NativeHeader LayoutFor(std::uint32_t num_blocks, std::uint32_t num_slots, std::uint32_t num_words) {
  NativeHeader h{};
  h.magic = kNativeMagic;
  h.version = kNativeVersion;
  h.header_size = kHeaderSize;
  h.num_blocks = num_blocks;
  h.num_slots = num_slots;
  h.num_words = num_words;
  h.blocks_offset = kHeaderSize;
  h.descriptors_offset = AlignUp(h.blocks_offset + std::uint64_t{num_blocks} * sizeof(Block));
  h.node_ids_offset = AlignUp(h.descriptors_offset + std::uint64_t{num_slots} * kDescriptorBytes);
  h.refs_offset = AlignUp(h.node_ids_offset + std::uint64_t{num_slots} * 4);
  h.weights_offset = AlignUp(h.refs_offset + std::uint64_t{num_slots} * 4);
  h.file_size = AlignUp(h.weights_offset + std::uint64_t{num_words} * 8);
  return h;
}

[[noreturn]] void Corrupt(const std::string& source, const std::string& what) {
  throw Error(ErrorCode::kCorrupt, source + ": " + what);
}

// The sections of a native file image, as pointers into it.
struct Sections {
  const Block* blocks = nullptr;
  const std::uint8_t* descriptors = nullptr;  // Null once the image is compacted.
  const NodeId* node_ids = nullptr;
  const std::uint32_t* refs = nullptr;
  const double* weights = nullptr;
};

}  // namespace

class Vocabulary::Impl {
 public:
  // The native file image; once compacted (Compact), without its descriptors
  // section, whose bytes the descent records then hold.
  AlignedBuffer image;
  bool compacted = false;
  NativeHeader header{};
  const Block* blocks = nullptr;
  const std::uint8_t* descriptors = nullptr;  // Null once compacted.
  const NodeId* node_ids = nullptr;
  const std::uint32_t* refs = nullptr;
  const double* weights = nullptr;
  std::uint32_t identity = 0;  // Vocabulary::checksum(), set by ComputeIdentity.
  // The descent records (BuildDescentRecords): the root's record is at line 0.
  AlignedBuffer records;
  std::uint32_t root_children = 0;
  // The whole file image again, made on the first Descent::kSections descent.
  mutable std::once_flag full_image_once;
  mutable AlignedBuffer full_image;
  mutable Sections full_sections;

  // The descent records (core/descent_records.h), derived from the
  // sections: one record of 64-byte lines per block, in block order. A
  // descent reads one record per level and learns from it where the next one
  // is and how long it is: one run of lines and one dependent miss per level,
  // where the sections take three runs and two misses (block record, then
  // descriptors and refs).
  void BuildDescentRecords() {
    const std::uint32_t num_blocks = header.num_blocks;
    std::vector<std::uint32_t> first_line(num_blocks);
    std::uint64_t lines = 0;
    for (std::uint32_t b = 0; b < num_blocks; ++b) {
      first_line[b] = static_cast<std::uint32_t>(lines);
      lines += kernels::RecordLines(blocks[b].num_children);
    }
    // At most 2^24 words at depths of at most 10 bound the blocks by 2^24 x 10
    // and the lines by about 3.6 per slot: far below kLeafBit, and linear in
    // the size of the file that holds them.
    records = AlignedBuffer(lines * 64);
    std::memset(records.data(), 0, records.size());
    for (std::uint32_t b = 0; b < num_blocks; ++b) {
      const Block& block = blocks[b];
      const std::uint32_t c = block.num_children;
      std::uint8_t* record = records.data() + std::size_t{first_line[b]} * 64;
      std::memcpy(record, descriptors + std::size_t{block.first_slot} * kDescriptorBytes,
                  std::size_t{c} * kDescriptorBytes);
      std::uint8_t* table = record + std::size_t{kernels::DescriptorLines(c)} * 64;
      std::memcpy(table, &block.first_slot, 4);
      for (std::uint32_t j = 0; j < c; ++j) {
        const std::uint32_t ref = refs[block.first_slot + j];
        const bool leaf = (ref & kLeafBit) != 0;
        const std::uint32_t link = leaf ? ref : first_line[ref];
        std::memcpy(table + kernels::LinkOffset(j), &link, 4);
        table[kernels::ChildrenOffset(c, j)] =
            leaf ? 0 : static_cast<std::uint8_t>(blocks[ref].num_children);
      }
    }
    root_children = blocks[0].num_children;
  }

  std::uint64_t DescriptorBytes() const {
    return std::uint64_t{header.num_slots} * kDescriptorBytes;
  }

  static Sections SectionsOf(const NativeHeader& h, const std::uint8_t* base, bool compacted) {
    // A compacted image lacks the descriptors section: what followed it moved
    // back by its size (a multiple of 32, so every section stays aligned).
    const std::uint64_t cut = compacted ? std::uint64_t{h.num_slots} * kDescriptorBytes : 0;
    Sections s;
    s.blocks = reinterpret_cast<const Block*>(base + h.blocks_offset);
    s.descriptors = compacted ? nullptr : base + h.descriptors_offset;
    s.node_ids = reinterpret_cast<const NodeId*>(base + h.node_ids_offset - cut);
    s.refs = reinterpret_cast<const std::uint32_t*>(base + h.refs_offset - cut);
    s.weights = reinterpret_cast<const double*>(base + h.weights_offset - cut);
    return s;
  }

  void BindSections() {
    if (!compacted) std::memcpy(&header, image.data(), sizeof(header));
    const Sections s = SectionsOf(header, image.data(), compacted);
    blocks = s.blocks;
    descriptors = s.descriptors;
    node_ids = s.node_ids;
    refs = s.refs;
    weights = s.weights;
  }

  // The last steps of every construction, once the sections are bound and
  // valid: the identity, the descent records, then the image without the
  // descriptors the records now hold.
  void Finish() {
    ComputeIdentity();
    BuildDescentRecords();
    Compact();
  }

  // Cuts the descriptors section out of the image once the records hold its
  // bytes, so that the tree keeps one copy of its descriptors.
  void Compact() {
    const std::uint64_t cut_at = header.descriptors_offset;
    const std::uint64_t cut = DescriptorBytes();
    AlignedBuffer compact(image.size() - cut);
    std::memcpy(compact.data(), image.data(), cut_at);
    std::memcpy(compact.data() + cut_at, image.data() + cut_at + cut, image.size() - cut_at - cut);
    image = std::move(compact);
    compacted = true;
    BindSections();
  }

  // Calls f(block, record) for every block and its descent record.
  template <typename F>
  void ForEachRecord(F f) const {
    std::uint64_t line = 0;
    for (std::uint32_t b = 0; b < header.num_blocks; ++b) {
      const std::uint32_t c = blocks[b].num_children;
      f(blocks[b], records.data() + line * 64);
      line += kernels::RecordLines(c);
    }
  }

  // The whole native file image, byte for byte the one the tree was made
  // from: the compacted image with the descriptors put back from the records.
  void WriteFullImage(std::uint8_t* out) const {
    const std::uint64_t cut_at = header.descriptors_offset;
    const std::uint64_t cut = DescriptorBytes();
    std::memcpy(out, image.data(), cut_at);
    std::memcpy(out + cut_at + cut, image.data() + cut_at, image.size() - cut_at);
    ForEachRecord([&](const Block& block, const std::uint8_t* record) {
      std::memcpy(out + cut_at + std::uint64_t{block.first_slot} * kDescriptorBytes, record,
                  std::size_t{block.num_children} * kDescriptorBytes);
    });
  }

  const Sections& FullSections() const {
    std::call_once(full_image_once, [this] {
      full_image = AlignedBuffer(image.size() + DescriptorBytes());
      WriteFullImage(full_image.data());
      full_sections = SectionsOf(header, full_image.data(), false);
    });
    return full_sections;
  }

  // Checks every structural invariant the descent and the writers rely on.
  void Validate(const std::string& source) const;

  // The identity (docs/formats.md, section 2.6): CRC-32C of the blocks, descriptors, node ids
  // and refs sections as stored, then of every weight rounded to binary32, then of L, scoring
  // and weighting as three i32.
  void ComputeIdentity() {
    const std::uint8_t* base = image.data();
    std::uint32_t crc =
        Crc32c(base + header.blocks_offset, header.weights_offset - header.blocks_offset);
    float rounded[1024];
    for (std::uint32_t first = 0; first < header.num_words; first += 1024) {
      const std::uint32_t count = std::min<std::uint32_t>(1024, header.num_words - first);
      for (std::uint32_t i = 0; i < count; ++i) {
        rounded[i] = static_cast<float>(weights[first + i]) + 0.0f;  // -0 counts as 0.
      }
      crc = Crc32c(rounded, count * sizeof(float), crc);
    }
    const std::int32_t shape[3] = {header.L, header.scoring, header.weighting};
    identity = Crc32c(shape, sizeof(shape), crc);
  }
};

void Vocabulary::Impl::Validate(const std::string& source) const {
  const NativeHeader& h = header;
  if (h.k < 0 || h.k > kMaxBranching) {
    Corrupt(source, "field k: " + std::to_string(h.k) + " out of range 0.." +
                        std::to_string(kMaxBranching));
  }
  if (h.L < kMinDepth || h.L > kMaxDepth) {
    Corrupt(source,
            "field L: " + std::to_string(h.L) + " out of range 1.." + std::to_string(kMaxDepth));
  }
  if (h.scoring < 0 || h.scoring > kMaxScoringType)
    Corrupt(source, "field scoring: " + std::to_string(h.scoring) + " out of range 0..5");
  if (h.weighting < 0 || h.weighting > kMaxWeightingType)
    Corrupt(source, "field weighting: " + std::to_string(h.weighting) + " out of range 0..3");
  if (h.num_blocks < 1) Corrupt(source, "field num_blocks: the tree has no root");
  if (h.num_slots < h.num_blocks || h.num_slots >= kLeafBit)
    Corrupt(source, "field num_slots out of range");
  if (h.num_words > kMaxWords) {
    Corrupt(source, "field num_words: " + std::to_string(h.num_words) + " beyond the limit of " +
                        std::to_string(kMaxWords) + " words");
  }
  if (h.num_words == 0 || h.num_words != h.num_slots - (h.num_blocks - 1)) {
    Corrupt(source, "field num_words: " + std::to_string(h.num_words) +
                        " does not equal the number of leaves");
  }
  std::vector<std::uint8_t> seen_word(h.num_words, 0);
  std::vector<std::uint8_t> seen_node(h.num_slots + 1, 0);
  std::vector<std::uint8_t> seen_block(h.num_blocks, 0);
  seen_block[0] = 1;
  std::uint32_t next_slot = 0;
  for (std::uint32_t b = 0; b < h.num_blocks; ++b) {
    const Block& block = blocks[b];
    const std::string where = "block " + std::to_string(b) + ": ";
    if (block.first_slot != next_slot || block.num_children == 0 ||
        block.num_children > h.num_slots - next_slot) {
      Corrupt(source, where + "children out of order or out of range");
    }
    if (block.num_children > static_cast<std::uint32_t>(kMaxBranching)) {
      Corrupt(source, where + std::to_string(block.num_children) +
                          " children, beyond the limit of " + std::to_string(kMaxBranching));
    }
    if (b == 0 ? (block.owner_slot != kNoSlot || block.depth != 0) : !seen_block[b]) {
      Corrupt(source, where + "not reached from the root");
    }
    if (block.depth >= static_cast<std::uint32_t>(h.L)) Corrupt(source, where + "deeper than L");
    next_slot += block.num_children;
    for (std::uint32_t s = block.first_slot; s < next_slot; ++s) {
      const NodeId id = node_ids[s];
      if (id == 0 || id > h.num_slots || seen_node[id]) {
        Corrupt(source, "slot " + std::to_string(s) + ": node id " + std::to_string(id) +
                            " invalid or repeated");
      }
      seen_node[id] = 1;
      const std::uint32_t ref = refs[s];
      if (ref & kLeafBit) {
        const std::uint32_t word = ref & ~kLeafBit;
        if (word >= h.num_words || seen_word[word]) {
          Corrupt(source, "slot " + std::to_string(s) + ": word id invalid or repeated");
        }
        seen_word[word] = 1;
        if (!std::isfinite(weights[word]) || weights[word] < 0) {
          Corrupt(source, "word " + std::to_string(word) + ": weight is negative or not finite");
        }
      } else {
        if (ref <= b || ref >= h.num_blocks || seen_block[ref] || blocks[ref].owner_slot != s ||
            blocks[ref].depth != block.depth + 1) {
          Corrupt(source, "slot " + std::to_string(s) + ": child block reference invalid");
        }
        seen_block[ref] = 1;
      }
    }
  }
  if (next_slot != h.num_slots) Corrupt(source, "slots not covered by blocks");
}

Vocabulary::Vocabulary(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Vocabulary::~Vocabulary() = default;

int Vocabulary::k() const { return impl_->header.k; }
int Vocabulary::L() const { return impl_->header.L; }
ScoringType Vocabulary::scoring() const { return static_cast<ScoringType>(impl_->header.scoring); }
WeightingType Vocabulary::weighting() const {
  return static_cast<WeightingType>(impl_->header.weighting);
}
std::size_t Vocabulary::num_nodes() const { return std::size_t{impl_->header.num_slots} + 1; }
std::size_t Vocabulary::num_words() const { return impl_->header.num_words; }
double Vocabulary::word_weight(WordId word) const {
  if (word >= impl_->header.num_words) {
    throw Error(ErrorCode::kInvalidArgument, "word id " + std::to_string(word) + " out of range");
  }
  return impl_->weights[word];
}
const double* Vocabulary::word_weights() const { return impl_->weights; }
std::uint32_t Vocabulary::checksum() const { return impl_->identity; }
std::size_t Vocabulary::memory_bytes() const { return impl_->image.size() + impl_->records.size(); }

std::vector<std::uint8_t> Vocabulary::NativeImage() const {
  std::vector<std::uint8_t> out(impl_->image.size() + impl_->DescriptorBytes());
  impl_->WriteFullImage(out.data());
  return out;
}

TreeStats Vocabulary::Stats() const {
  const Impl& v = *impl_;
  TreeStats stats;
  stats.nodes_at_depth.assign(static_cast<std::size_t>(L()) + 1, 0);
  stats.words_at_depth.assign(static_cast<std::size_t>(L()) + 1, 0);
  stats.nodes_at_depth[0] = 1;
  for (std::uint32_t b = 0; b < v.header.num_blocks; ++b) {
    const Block& block = v.blocks[b];
    const std::size_t child_depth = block.depth + 1;
    stats.nodes_at_depth[child_depth] += block.num_children;
    for (std::uint32_t s = block.first_slot; s < block.first_slot + block.num_children; ++s) {
      if (v.refs[s] & kLeafBit) ++stats.words_at_depth[child_depth];
    }
  }
  for (std::uint32_t w = 0; w < v.header.num_words; ++w) {
    if (v.weights[w] == 0) ++stats.dead_words;
  }
  return stats;
}

TreeSpec Vocabulary::ToSpec() const {
  const Impl& v = *impl_;
  TreeSpec spec;
  spec.k = k();
  spec.L = L();
  spec.scoring = scoring();
  spec.weighting = weighting();
  spec.nodes.resize(v.header.num_slots);
  // Id order keeps sibling order only where siblings' ids increase; otherwise
  // the breadth-first slot order is used, which always keeps it.
  bool id_order_keeps_siblings = true;
  for (std::uint32_t b = 0; b < v.header.num_blocks && id_order_keeps_siblings; ++b) {
    const Block& block = v.blocks[b];
    for (std::uint32_t s = block.first_slot + 1; s < block.first_slot + block.num_children; ++s) {
      if (v.node_ids[s] < v.node_ids[s - 1]) {
        id_order_keeps_siblings = false;
        break;
      }
    }
  }
  v.ForEachRecord([&](const Block& block, const std::uint8_t* descent_record) {
    const NodeId parent = block.owner_slot == kNoSlot ? 0 : v.node_ids[block.owner_slot];
    for (std::uint32_t s = block.first_slot; s < block.first_slot + block.num_children; ++s) {
      NodeRecord& record = spec.nodes[id_order_keeps_siblings ? v.node_ids[s] - 1 : s];
      record.id = v.node_ids[s];
      record.parent = parent;
      std::memcpy(record.descriptor.data(),
                  descent_record + std::size_t{s - block.first_slot} * kDescriptorBytes,
                  kDescriptorBytes);
      record.is_leaf = (v.refs[s] & kLeafBit) != 0;
      record.word = record.is_leaf ? (v.refs[s] & ~kLeafBit) : 0;
      record.weight = record.is_leaf ? v.weights[record.word] : 0.0;
    }
  });
  return spec;
}

void AssignWordIdsInFileOrder(TreeSpec* spec) {
  WordId next = 0;
  for (NodeRecord& node : spec->nodes) {
    if (node.is_leaf) node.word = next++;
  }
}

std::shared_ptr<const Vocabulary> Vocabulary::FromSpec(const TreeSpec& spec,
                                                       const std::string& source) {
  if (spec.k < 0 || spec.k > kMaxBranching) {
    Corrupt(source,
            "k = " + std::to_string(spec.k) + " out of range 0.." + std::to_string(kMaxBranching));
  }
  if (spec.L < kMinDepth || spec.L > kMaxDepth) {
    Corrupt(source,
            "L = " + std::to_string(spec.L) + " out of range 1.." + std::to_string(kMaxDepth));
  }
  if (static_cast<int>(spec.scoring) < 0 || static_cast<int>(spec.scoring) > kMaxScoringType) {
    Corrupt(source, "scoring type out of range 0..5");
  }
  if (static_cast<int>(spec.weighting) < 0 ||
      static_cast<int>(spec.weighting) > kMaxWeightingType) {
    Corrupt(source, "weighting type out of range 0..3");
  }
  const std::size_t n = spec.nodes.size();
  if (n == 0) Corrupt(source, "the tree has no nodes below the root");
  if (n >= kLeafBit) Corrupt(source, "too many nodes");

  // index_of[id] = position in spec.nodes; ids must be exactly 1..n.
  std::vector<std::uint32_t> index_of(n + 1, kNoSlot);
  std::size_t num_leaves = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const NodeRecord& node = spec.nodes[i];
    if (node.id == 0 || node.id > n) {
      Corrupt(source, "node " + std::to_string(node.id) + ": ids must be 1.." + std::to_string(n));
    }
    if (index_of[node.id] != kNoSlot)
      Corrupt(source, "node " + std::to_string(node.id) + ": duplicate id");
    index_of[node.id] = static_cast<std::uint32_t>(i);
    if (node.is_leaf) ++num_leaves;
  }
  if (num_leaves > kMaxWords) {
    Corrupt(source, std::to_string(num_leaves) + " words, beyond the limit of " +
                        std::to_string(kMaxWords));
  }
  // Children of each node (root = id 0), in order of appearance.
  std::vector<std::uint32_t> child_begin(n + 2, 0);
  for (const NodeRecord& node : spec.nodes) {
    if (node.parent > n) {
      Corrupt(source, "node " + std::to_string(node.id) + ": parent " +
                          std::to_string(node.parent) + " does not exist");
    }
    ++child_begin[node.parent + 1];
  }
  for (std::size_t id = 0; id <= n; ++id) child_begin[id + 1] += child_begin[id];
  std::vector<std::uint32_t> children(n);
  {
    std::vector<std::uint32_t> fill(child_begin.begin(), child_begin.end() - 1);
    for (std::size_t i = 0; i < n; ++i)
      children[fill[spec.nodes[i].parent]++] = static_cast<std::uint32_t>(i);
  }
  for (const NodeRecord& node : spec.nodes) {
    const bool has_children = child_begin[node.id + 1] > child_begin[node.id];
    if (node.is_leaf && has_children)
      Corrupt(source, "node " + std::to_string(node.id) + ": a leaf with children");
    if (!node.is_leaf && !has_children) {
      Corrupt(source, "node " + std::to_string(node.id) + ": an internal node without children");
    }
    if (node.is_leaf) {
      if (node.word >= num_leaves) {
        Corrupt(source, "node " + std::to_string(node.id) + ": word id " +
                            std::to_string(node.word) + " out of range 0.." +
                            std::to_string(num_leaves - 1));
      }
      if (!std::isfinite(node.weight) || node.weight < 0) {
        Corrupt(source, "node " + std::to_string(node.id) + ": weight is negative or not finite");
      }
    }
  }
  if (child_begin[1] == 0) Corrupt(source, "the root has no children");

  const std::uint32_t num_blocks = static_cast<std::uint32_t>(n - num_leaves + 1);
  const auto num_slots = static_cast<std::uint32_t>(n);
  const auto num_words = static_cast<std::uint32_t>(num_leaves);
  NativeHeader layout = LayoutFor(num_blocks, num_slots, num_words);
  layout.k = spec.k;
  layout.L = spec.L;
  layout.scoring = static_cast<int>(spec.scoring);
  layout.weighting = static_cast<int>(spec.weighting);

  auto impl = std::make_unique<Impl>();
  impl->image = AlignedBuffer(layout.file_size);
  std::memset(impl->image.data(), 0, layout.file_size);
  std::uint8_t* base = impl->image.data();
  auto* blocks = reinterpret_cast<Block*>(base + layout.blocks_offset);
  std::uint8_t* descriptors = base + layout.descriptors_offset;
  auto* node_ids = reinterpret_cast<NodeId*>(base + layout.node_ids_offset);
  auto* refs = reinterpret_cast<std::uint32_t*>(base + layout.refs_offset);
  auto* weights = reinterpret_cast<double*>(base + layout.weights_offset);

  // Breadth first: block b's node is block_node[b] (0 = root).
  std::vector<NodeId> block_node;
  block_node.reserve(num_blocks);
  block_node.push_back(0);
  std::vector<std::uint8_t> word_seen(num_words, 0);
  std::uint32_t next_slot = 0;
  for (std::uint32_t b = 0; b < block_node.size(); ++b) {
    const NodeId owner = block_node[b];
    Block& block = blocks[b];
    block.first_slot = next_slot;
    block.num_children = child_begin[owner + 1] - child_begin[owner];
    if (block.num_children > static_cast<std::uint32_t>(kMaxBranching)) {
      Corrupt(source, "node " + std::to_string(owner) + ": " + std::to_string(block.num_children) +
                          " children, beyond the limit of " + std::to_string(kMaxBranching));
    }
    if (b == 0) {
      block.owner_slot = kNoSlot;
      block.depth = 0;
    }
    if (block.depth >= static_cast<std::uint32_t>(spec.L)) {
      Corrupt(source, "node " + std::to_string(owner) +
                          ": the tree is deeper than L = " + std::to_string(spec.L));
    }
    for (std::uint32_t c = child_begin[owner]; c < child_begin[owner + 1]; ++c) {
      const NodeRecord& child = spec.nodes[children[c]];
      const std::uint32_t slot = next_slot++;
      std::memcpy(descriptors + std::size_t{slot} * kDescriptorBytes, child.descriptor.data(),
                  kDescriptorBytes);
      node_ids[slot] = child.id;
      if (child.is_leaf) {
        if (word_seen[child.word]) {
          Corrupt(source, "node " + std::to_string(child.id) + ": word id " +
                              std::to_string(child.word) + " repeated");
        }
        word_seen[child.word] = 1;
        refs[slot] = kLeafBit | child.word;
        weights[child.word] = child.weight;
      } else {
        const auto child_block = static_cast<std::uint32_t>(block_node.size());
        block_node.push_back(child.id);
        refs[slot] = child_block;
        blocks[child_block].owner_slot = slot;
        blocks[child_block].depth = block.depth + 1;
      }
    }
  }
  if (next_slot != num_slots) {
    // Some nodes hang off a cycle that never reaches the root.
    std::vector<std::uint8_t> placed(n + 1, 0);
    for (std::uint32_t s = 0; s < next_slot; ++s) placed[node_ids[s]] = 1;
    for (const NodeRecord& node : spec.nodes) {
      if (!placed[node.id])
        Corrupt(source,
                "node " + std::to_string(node.id) + ": not reachable from the root (cycle)");
    }
  }
  layout.payload_crc = Crc32c(base + kHeaderSize, layout.file_size - kHeaderSize);
  layout.header_crc = Crc32c(&layout, offsetof(NativeHeader, header_crc));
  std::memcpy(base, &layout, sizeof(layout));
  impl->BindSections();
  impl->Finish();
  return std::shared_ptr<const Vocabulary>(new Vocabulary(std::move(impl)));
}

std::shared_ptr<const Vocabulary> Vocabulary::FromNativeImage(AlignedBuffer file,
                                                              const std::string& source) {
  if (file.size() < kHeaderSize) {
    Corrupt(source, "offset 0: file of " + std::to_string(file.size()) +
                        " bytes is shorter than the 128-byte header");
  }
  NativeHeader h;
  std::memcpy(&h, file.data(), sizeof(h));
  if (h.magic != kNativeMagic)
    Corrupt(source, "offset 0: not an hbrb native vocabulary (bad magic)");
  if (h.version != kNativeVersion) {
    throw Error(ErrorCode::kUnsupported,
                source + ": offset 8: native format version " + std::to_string(h.version) +
                    " is not supported (expected " + std::to_string(kNativeVersion) + ")");
  }
  if (h.header_crc != Crc32c(&h, offsetof(NativeHeader, header_crc))) {
    Corrupt(source, "offset 100: header checksum mismatch");
  }
  const NativeHeader expected = LayoutFor(h.num_blocks, h.num_slots, h.num_words);
  if (h.header_size != kHeaderSize || h.blocks_offset != expected.blocks_offset ||
      h.descriptors_offset != expected.descriptors_offset ||
      h.node_ids_offset != expected.node_ids_offset || h.refs_offset != expected.refs_offset ||
      h.weights_offset != expected.weights_offset || h.file_size != expected.file_size) {
    Corrupt(source, "offset 12: section layout does not match the node counts");
  }
  if (file.size() != h.file_size) {
    Corrupt(source, "offset " + std::to_string(std::min<std::uint64_t>(file.size(), h.file_size)) +
                        ": file is " + std::to_string(file.size()) + " bytes, header says " +
                        std::to_string(h.file_size) +
                        (file.size() < h.file_size ? " (truncated)" : ""));
  }
  const std::uint32_t crc = Crc32c(file.data() + kHeaderSize, file.size() - kHeaderSize);
  if (crc != h.payload_crc) Corrupt(source, "offset 128: payload checksum mismatch");
  auto impl = std::make_unique<Impl>();
  impl->image = std::move(file);
  impl->BindSections();
  impl->Validate(source);
  impl->Finish();
  return std::shared_ptr<const Vocabulary>(new Vocabulary(std::move(impl)));
}

// ---------------------------------------------------------------------------
// Quantisation.

namespace {

// Descent::kSections.
void QuantizeOverSections(const Sections& v, const kernels::NearestFn nearest,
                          const std::uint8_t* descriptors, std::size_t n, WordId* words,
                          NodeId* fv_nodes, int fv_depth) {
  // Descriptors descend in groups, one level at a time, so that the memory
  // loads of one group's next level overlap (prefetched) with the Hamming work
  // of the others.
  constexpr std::size_t kGroup = 32;
  for (std::size_t base = 0; base < n; base += kGroup) {
    const std::size_t m = std::min(kGroup, n - base);
    std::uint32_t block_of[kGroup];
    std::uint32_t pending[kGroup];
    std::size_t num_pending = m;
    for (std::size_t i = 0; i < m; ++i) {
      block_of[i] = 0;
      pending[i] = static_cast<std::uint32_t>(i);
      if (fv_nodes) fv_nodes[base + i] = 0;
    }
    while (num_pending > 0) {
      std::size_t still_pending = 0;
      for (std::size_t p = 0; p < num_pending; ++p) {
        const std::uint32_t i = pending[p];
        const Block& block = v.blocks[block_of[i]];
        const std::uint32_t slot =
            block.first_slot +
            nearest(descriptors + (base + i) * kDescriptorBytes,
                    v.descriptors + std::size_t{block.first_slot} * kDescriptorBytes,
                    block.num_children);
        const std::uint32_t ref = v.refs[slot];
        const int child_depth = static_cast<int>(block.depth) + 1;
        const bool leaf = (ref & kLeafBit) != 0;
        if (fv_nodes && (child_depth == fv_depth || (leaf && child_depth < fv_depth))) {
          fv_nodes[base + i] = v.node_ids[slot];
        }
        if (leaf) {
          words[base + i] = ref & ~kLeafBit;
          // Transform reads the weight next; fetch it while the others descend.
          __builtin_prefetch(v.weights + (ref & ~kLeafBit));
        } else {
          block_of[i] = ref;
          __builtin_prefetch(&v.blocks[ref]);
          pending[still_pending++] = i;
        }
      }
      num_pending = still_pending;
      for (std::size_t p = 0; p < num_pending; ++p) {
        const Block& next = v.blocks[block_of[pending[p]]];
        const std::uint8_t* first = v.descriptors + std::size_t{next.first_slot} * kDescriptorBytes;
        const std::size_t bytes = std::size_t{next.num_children} * kDescriptorBytes;
        for (std::size_t offset = 0; offset < bytes; offset += 64)
          __builtin_prefetch(first + offset);
        // The refs of the children may straddle two lines.
        __builtin_prefetch(v.refs + next.first_slot);
        __builtin_prefetch(v.refs + next.first_slot + next.num_children - 1);
      }
    }
  }
}

}  // namespace

void Vocabulary::Quantize(const std::uint8_t* descriptors, std::size_t n, WordId* words,
                          NodeId* fv_nodes, int levelsup, SimdLevel level, Descent descent) const {
  // Depth of the FeatureVector node; 0 means the root. Any int is safe:
  // levelsup >= L gives the root, a negative one the leaves (as 0).
  const int fv_depth = levelsup >= L() ? 0 : L() - std::max(levelsup, 0);
  if (descent == Descent::kSections) {
    QuantizeOverSections(impl_->FullSections(), kernels::KernelsFor(level).baseline_nearest,
                         descriptors, n, words, fv_nodes, fv_depth);
  } else {
    const kernels::DescentRecords tree{impl_->records.data(), impl_->root_children, impl_->node_ids,
                                       impl_->weights};
    kernels::KernelsFor(level).descend(tree, descriptors, n, words, fv_nodes, fv_depth);
  }
}

namespace {

// Features are numbered in 32 bits (FeatureNode::features, the sort keys).
void CheckFeatureCount(std::size_t n, const char* what) {
  if (n > std::numeric_limits<std::uint32_t>::max()) {
    throw Error(ErrorCode::kInvalidArgument, std::string(what) + ": " + std::to_string(n) +
                                                 " descriptors; at most 4294967295 per call");
  }
}

}  // namespace

void BuildBowVector(const Vocabulary& vocabulary, const WordId* words, std::size_t n,
                    BowVector* bow) {
  CheckFeatureCount(n, "BuildBowVector");
  std::vector<std::uint64_t> keys(n), scratch;
  std::uint32_t max_word = 0;
  for (std::size_t i = 0; i < n; ++i) {
    keys[i] = (std::uint64_t{words[i]} << 32) | i;
    max_word = std::max(max_word, words[i]);
  }
  SortKeys(max_word, &keys, &scratch);
  bow->clear();
  const WeightingType weighting = vocabulary.weighting();
  const double* weights = vocabulary.word_weights();
  const bool per_feature = weighting == WeightingType::kTf || weighting == WeightingType::kTfIdf;
  for (std::size_t i = 0; i < n;) {
    const auto word = static_cast<WordId>(keys[i] >> 32);
    std::size_t j = i;
    while (j < n && (keys[j] >> 32) == word) ++j;
    const double weight = weights[word];
    if (weight > 0) {
      double value = weight;
      if (per_feature) {
        for (std::size_t r = i + 1; r < j; ++r) value += weight;
      }
      bow->push_back({word, value});
    }
    i = j;
  }
  if (vocabulary.scoring() == ScoringType::kDotProduct) {
    // DBoW2 divides TF and TF-IDF vectors by their number of distinct words
    // when the scoring type applies no norm.
    if (per_feature && !bow->empty()) {
      const double distinct = static_cast<double>(bow->size());
      for (BowEntry& e : *bow) e.value /= distinct;
    }
  } else {
    NormalizeForScoring(bow, vocabulary.scoring());
  }
}

void Vocabulary::Transform(const std::uint8_t* descriptors, std::size_t n, BowVector* bow,
                           FeatureVector* fv, int levelsup, SimdLevel level,
                           Descent descent) const {
  CheckFeatureCount(n, "Transform");
  std::vector<WordId> words(n);
  std::vector<NodeId> nodes(fv ? n : 0);
  Quantize(descriptors, n, words.data(), fv ? nodes.data() : nullptr, levelsup, level, descent);
  if (bow) BuildBowVector(*this, words.data(), n, bow);
  if (fv) {
    std::vector<std::uint64_t> keys, scratch;
    keys.reserve(n);
    std::uint32_t max_node = 0;
    for (std::size_t i = 0; i < n; ++i) {
      if (impl_->weights[words[i]] > 0) {
        keys.push_back((std::uint64_t{nodes[i]} << 32) | i);
        max_node = std::max(max_node, nodes[i]);
      }
    }
    SortKeys(max_node, &keys, &scratch);
    // One FeatureNode per run of a node; the nodes already in *fv keep their
    // features' storage, so a reused FeatureVector allocates nothing.
    std::size_t num_nodes = 0;
    for (std::size_t i = 0; i < keys.size();) {
      const auto node = static_cast<NodeId>(keys[i] >> 32);
      std::size_t end = i + 1;
      while (end < keys.size() && (keys[end] >> 32) == node) ++end;
      if (num_nodes == fv->size()) fv->emplace_back();
      FeatureNode& out = (*fv)[num_nodes++];
      out.node = node;
      out.features.resize(end - i);
      for (std::size_t r = i; r < end; ++r) {
        out.features[r - i] = static_cast<std::uint32_t>(keys[r] & 0xFFFFFFFFu);
      }
      i = end;
    }
    fv->resize(num_nodes);
  }
}

void Vocabulary::TransformBatch(const std::vector<DescriptorSpan>& images,
                                std::vector<BowVector>* bows, std::vector<FeatureVector>* fvs,
                                int levelsup, SimdLevel level) const {
  bows->resize(images.size());
  if (fvs) fvs->resize(images.size());
  for (std::size_t i = 0; i < images.size(); ++i) {
    Transform(images[i].data, images[i].count, &(*bows)[i], fvs ? &(*fvs)[i] : nullptr, levelsup,
              level);
  }
}

}  // namespace hbrb
