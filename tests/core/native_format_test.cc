#include <gtest/gtest.h>

#include <cstring>

#include "hbrb/core/vocabulary.h"
#include "hbrb/util/error.h"
#include "test_support.h"

namespace hbrb {
namespace {

using testing::RandomTreeSpec;

AlignedBuffer ToBuffer(const std::vector<std::uint8_t>& bytes) {
  AlignedBuffer buffer(bytes.size());
  if (!bytes.empty()) std::memcpy(buffer.data(), bytes.data(), bytes.size());
  return buffer;
}

// Bitwise CRC-32C, independent of the library's table and hardware versions.
std::uint32_t ReferenceCrc32c(const std::uint8_t* data, std::size_t size) {
  std::uint32_t crc = 0xFFFFFFFFu;
  for (std::size_t i = 0; i < size; ++i) {
    crc ^= data[i];
    for (int bit = 0; bit < 8; ++bit) crc = (crc >> 1) ^ (0x82F63B78u & (0u - (crc & 1u)));
  }
  return ~crc;
}

// Recomputes both checksums of a native image after an edit.
void Reseal(std::vector<std::uint8_t>* image) {
  const std::uint32_t payload = ReferenceCrc32c(image->data() + 128, image->size() - 128);
  std::memcpy(image->data() + 96, &payload, 4);
  const std::uint32_t header = ReferenceCrc32c(image->data(), 100);
  std::memcpy(image->data() + 100, &header, 4);
}

TEST(NativeFormatTest, RoundTripKeepsEveryNode) {
  const TreeSpec spec = RandomTreeSpec(7, 4, 11, /*ragged=*/true, 1);
  const VocabularyPtr original = Vocabulary::FromSpec(spec, "spec");
  const std::vector<std::uint8_t> image = original->NativeImage();
  const VocabularyPtr loaded = Vocabulary::FromNativeImage(ToBuffer(image), "voc.hbrb");
  EXPECT_EQ(loaded->checksum(), original->checksum());
  EXPECT_EQ(loaded->NativeImage(), image);
  const TreeSpec back = loaded->ToSpec();
  ASSERT_EQ(back.nodes.size(), spec.nodes.size());
  for (std::size_t i = 0; i < spec.nodes.size(); ++i) {
    EXPECT_EQ(back.nodes[i].id, spec.nodes[i].id);
    EXPECT_EQ(back.nodes[i].parent, spec.nodes[i].parent);
    EXPECT_EQ(back.nodes[i].descriptor, spec.nodes[i].descriptor);
  }
}

// The loaded tree keeps its descriptors only in its descent records, and puts
// the file back together from them: byte for byte, padding between sections
// included, whatever bytes the padding held.
TEST(NativeFormatTest, TheImageIsGivenBackByteForByte) {
  // A ragged tree of an odd number of slots, so that its descriptors section
  // ends half way through a line.
  std::vector<std::uint8_t> image;
  std::uint32_t num_slots = 0;
  for (std::uint32_t seed = 12; num_slots % 2 == 0; ++seed) {
    image =
        Vocabulary::FromSpec(RandomTreeSpec(5, 3, seed, /*ragged=*/true, 1), "spec")->NativeImage();
    std::memcpy(&num_slots, image.data() + 36, 4);
  }
  std::uint64_t descriptors_offset, node_ids_offset;
  std::memcpy(&descriptors_offset, image.data() + 56, 8);
  std::memcpy(&node_ids_offset, image.data() + 64, 8);
  const std::uint64_t padding = descriptors_offset + 32ull * num_slots;
  ASSERT_LT(padding, node_ids_offset) << "the tree's slot count leaves no padding to test";
  for (std::uint64_t at = padding; at < node_ids_offset; ++at) image[at] = 0xA5;
  Reseal(&image);
  const VocabularyPtr loaded = Vocabulary::FromNativeImage(ToBuffer(image), "padded.hbrb");
  EXPECT_EQ(loaded->NativeImage(), image);
  // One copy of the descriptors: on a full k = 10 tree the records cost the
  // image's descriptors section plus a table line per block, well under a
  // second copy of the descriptors.
  const VocabularyPtr full = Vocabulary::FromSpec(testing::FullTreeSpec(10, 3, 14), "full");
  const std::size_t descriptor_bytes = 32 * (full->num_nodes() - 1);
  EXPECT_LT(full->memory_bytes(), full->NativeImage().size() + descriptor_bytes / 2);
  // The sections descent, which rebuilds the image for itself, agrees.
  const std::vector<std::uint8_t> queries = testing::RandomDescriptors(300, 13);
  std::vector<WordId> words(300), section_words(300);
  loaded->Quantize(queries.data(), 300, words.data());
  loaded->Quantize(queries.data(), 300, section_words.data(), nullptr, 0, SimdLevel::kBest,
                   Descent::kSections);
  EXPECT_EQ(words, section_words);
}

// The header's payload_crc and the identity (docs/formats.md, sections 2.1
// and 2.6), each recomputed from the image with the bitwise CRC.
TEST(NativeFormatTest, ChecksumsMatchAnIndependentCrc32c) {
  const VocabularyPtr vocabulary = Vocabulary::FromSpec(RandomTreeSpec(4, 3, 1), "spec");
  const std::vector<std::uint8_t> image = vocabulary->NativeImage();
  std::uint32_t payload_crc = 0;
  std::memcpy(&payload_crc, image.data() + 96, 4);
  EXPECT_EQ(payload_crc, ReferenceCrc32c(image.data() + 128, image.size() - 128));

  std::uint64_t blocks_offset = 0, weights_offset = 0;
  std::memcpy(&blocks_offset, image.data() + 48, 8);
  std::memcpy(&weights_offset, image.data() + 80, 8);
  ASSERT_LT(blocks_offset, weights_offset);
  ASSERT_LE(weights_offset, image.size());
  std::vector<std::uint8_t> identity_bytes(
      image.begin() + static_cast<std::ptrdiff_t>(blocks_offset),
      image.begin() + static_cast<std::ptrdiff_t>(weights_offset));
  for (std::size_t w = 0; w < vocabulary->num_words(); ++w) {
    const float rounded =
        static_cast<float>(vocabulary->word_weight(static_cast<WordId>(w))) + 0.0f;
    std::uint8_t bytes[4];
    std::memcpy(bytes, &rounded, 4);
    identity_bytes.insert(identity_bytes.end(), bytes, bytes + 4);
  }
  const std::int32_t shape[3] = {vocabulary->L(), static_cast<std::int32_t>(vocabulary->scoring()),
                                 static_cast<std::int32_t>(vocabulary->weighting())};
  const auto* shape_bytes = reinterpret_cast<const std::uint8_t*>(shape);
  identity_bytes.insert(identity_bytes.end(), shape_bytes, shape_bytes + sizeof(shape));
  EXPECT_EQ(vocabulary->checksum(), ReferenceCrc32c(identity_bytes.data(), identity_bytes.size()));
  EXPECT_NE(vocabulary->checksum(), payload_crc);
}

void ExpectCorrupt(const std::vector<std::uint8_t>& image, const std::string& what) {
  try {
    Vocabulary::FromNativeImage(ToBuffer(image), "bad.hbrb");
    FAIL() << "accepted " << what;
  } catch (const Error& e) {
    EXPECT_TRUE(e.code() == ErrorCode::kCorrupt || e.code() == ErrorCode::kUnsupported) << e.what();
    EXPECT_NE(std::string(e.what()).find("bad.hbrb"), std::string::npos) << e.what();
  }
}

TEST(NativeFormatTest, EveryTruncationIsRejected) {
  const std::vector<std::uint8_t> image =
      Vocabulary::FromSpec(RandomTreeSpec(3, 2, 2), "spec")->NativeImage();
  for (std::size_t size = 0; size < image.size(); ++size) {
    ExpectCorrupt(std::vector<std::uint8_t>(image.begin(), image.begin() + size),
                  "a file truncated to " + std::to_string(size) + " bytes");
  }
  std::vector<std::uint8_t> longer = image;
  longer.push_back(0);
  ExpectCorrupt(longer, "trailing bytes");
}

TEST(NativeFormatTest, EveryFlippedByteIsRejected) {
  const std::vector<std::uint8_t> image =
      Vocabulary::FromSpec(RandomTreeSpec(3, 2, 3), "spec")->NativeImage();
  for (std::size_t offset = 0; offset < image.size(); ++offset) {
    // Reserved header bytes after the header checksum are not covered by it.
    if (offset >= 104 && offset < 128) continue;
    std::vector<std::uint8_t> bad = image;
    bad[offset] ^= 0x10;
    ExpectCorrupt(bad, "a flipped byte at " + std::to_string(offset));
  }
}

TEST(NativeFormatTest, StructuralDamageBehindAValidChecksumIsRejected) {
  const VocabularyPtr vocabulary = Vocabulary::FromSpec(RandomTreeSpec(3, 3, 4, false, 3), "spec");
  const std::vector<std::uint8_t> image = vocabulary->NativeImage();
  std::uint64_t refs_offset, node_ids_offset, blocks_offset;
  std::memcpy(&blocks_offset, image.data() + 48, 8);
  std::memcpy(&node_ids_offset, image.data() + 64, 8);
  std::memcpy(&refs_offset, image.data() + 72, 8);
  std::uint32_t num_slots;
  std::memcpy(&num_slots, image.data() + 36, 4);
  std::mt19937 rng(5);
  int rejected = 0;
  for (int trial = 0; trial < 300; ++trial) {
    std::vector<std::uint8_t> bad = image;
    const std::uint64_t region =
        std::vector<std::uint64_t>{blocks_offset, node_ids_offset, refs_offset}[trial % 3];
    const std::uint64_t offset = region + 4 * (rng() % num_slots);
    if (offset + 4 > bad.size()) continue;
    std::uint32_t value;
    std::memcpy(&value, bad.data() + offset, 4);
    const std::uint32_t replacement = value ^ (1u << (rng() % 32));
    std::memcpy(bad.data() + offset, &replacement, 4);
    Reseal(&bad);
    try {
      Vocabulary::FromNativeImage(ToBuffer(bad), "bad.hbrb");
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kCorrupt);
      ++rejected;
    }
  }
  // Nearly every such edit breaks an invariant (a few land in padding).
  EXPECT_GT(rejected, 200);
}

// A native image, by the layout of docs/formats.md section 2, of a root with
// `children` leaf children (word j at slot j, node id j + 1, weight 1).
std::vector<std::uint8_t> FlatRootImage(std::uint32_t children) {
  const auto align = [](std::uint64_t v) { return (v + 63) / 64 * 64; };
  const std::uint64_t blocks = 128;
  const std::uint64_t descriptors = align(blocks + 16);
  const std::uint64_t node_ids = align(descriptors + 32ull * children);
  const std::uint64_t refs = align(node_ids + 4ull * children);
  const std::uint64_t weights = align(refs + 4ull * children);
  const std::uint64_t file_size = align(weights + 8ull * children);
  std::vector<std::uint8_t> image(file_size, 0);
  const auto put32 = [&](std::uint64_t at, std::uint32_t v) { std::memcpy(&image[at], &v, 4); };
  const auto put64 = [&](std::uint64_t at, std::uint64_t v) { std::memcpy(&image[at], &v, 8); };
  put64(0, 0x00434F5642524248ull);
  put32(8, 1);
  put32(12, 128);
  put32(16, 255);  // k
  put32(20, 1);    // L
  put32(32, 1);    // num_blocks
  put32(36, children);
  put32(40, children);
  put64(48, blocks);
  put64(56, descriptors);
  put64(64, node_ids);
  put64(72, refs);
  put64(80, weights);
  put64(88, file_size);
  put32(blocks, 0);                // first_slot
  put32(blocks + 4, children);     // num_children
  put32(blocks + 8, 0xFFFFFFFFu);  // owner_slot: none
  for (std::uint32_t j = 0; j < children; ++j) {
    image[descriptors + 32ull * j + j % 32] = static_cast<std::uint8_t>(1u << (j / 32 % 8));
    put32(node_ids + 4ull * j, j + 1);
    put32(refs + 4ull * j, 0x80000000u | j);
    const double weight = 1;
    std::memcpy(&image[weights + 8ull * j], &weight, 8);
  }
  Reseal(&image);
  return image;
}

TEST(NativeFormatTest, ANodeOfMoreChildrenThanAnyKIsRejected) {
  const VocabularyPtr widest = Vocabulary::FromNativeImage(ToBuffer(FlatRootImage(255)), "w.hbrb");
  EXPECT_EQ(widest->num_words(), 255u);
  // Every child is its own word: the descent finds each child's descriptor.
  const std::vector<std::uint8_t> image = FlatRootImage(255);
  for (std::uint32_t j = 0; j < 255; ++j) {
    WordId word = 0;
    widest->Quantize(image.data() + 192 + 32ull * j, 1, &word);
    EXPECT_EQ(word, j);
  }
  try {
    Vocabulary::FromNativeImage(ToBuffer(FlatRootImage(256)), "wide.hbrb");
    FAIL() << "a root of 256 children was accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kCorrupt);
    EXPECT_NE(std::string(e.what()).find("wide.hbrb: block 0: 256 children, beyond the limit"),
              std::string::npos)
        << e.what();
  }
}

TEST(NativeFormatTest, WrongMagicAndVersionAreNamed) {
  std::vector<std::uint8_t> image =
      Vocabulary::FromSpec(RandomTreeSpec(3, 2, 6), "spec")->NativeImage();
  std::vector<std::uint8_t> bad = image;
  bad[0] = 'X';
  try {
    Vocabulary::FromNativeImage(ToBuffer(bad), "bad.hbrb");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("magic"), std::string::npos) << e.what();
  }
  bad = image;
  bad[8] = 9;
  Reseal(&bad);
  try {
    Vocabulary::FromNativeImage(ToBuffer(bad), "bad.hbrb");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kUnsupported);
    EXPECT_NE(std::string(e.what()).find("version 9"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace hbrb
