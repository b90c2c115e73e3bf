// Truncated, flipped and foreign bytes: every reader throws hbrb::Error or
// (where the damage leaves a valid file) yields a usable tree; none crashes.
#include <charconv>
#include <string>
#include <vector>

#include "formats_test_util.h"
#include "io_testing_gzip.h"

namespace hbrb::testing {

std::vector<std::uint8_t> HandmadeFbow();
std::vector<std::uint8_t> HandmadeDbow3(std::uint8_t compressed);

namespace {

// A valid result must be a working tree.
void ExpectUsable(const VocabularyPtr& vocabulary) {
  if (vocabulary == nullptr) return;
  ASSERT_GE(vocabulary->num_nodes(), 1u);
  std::vector<std::uint8_t> descriptors = RandomDescriptors(20, 1);
  BowVector bow;
  vocabulary->Transform(descriptors.data(), 20, &bow);
  for (const BowEntry& entry : bow) EXPECT_LT(entry.word, vocabulary->num_words());
}

std::string Shortest(double value) {
  char buffer[32];
  auto end = std::to_chars(buffer, buffer + sizeof(buffer), value);
  return std::string(buffer, end.ptr);
}

std::string DbowYaml(const TreeSpec& spec, bool dbow3_prefix) {
  std::string out = "%YAML:1.0\n---\nvocabulary:\n";
  out += "   k: " + std::to_string(spec.k) + "\n   L: " + std::to_string(spec.L) + "\n";
  out += "   scoringType: " + std::to_string(static_cast<int>(spec.scoring)) + "\n";
  out += "   weightingType: " + std::to_string(static_cast<int>(spec.weighting)) + "\n";
  out += "   nodes:\n";
  for (const NodeRecord& node : spec.nodes) {
    out += "      - { nodeId:" + std::to_string(node.id) +
           ", parentId:" + std::to_string(node.parent) + ", weight:" + Shortest(node.weight) +
           ",\n";
    out += "          descriptor:\"";
    if (dbow3_prefix) out += "0 32 ";
    for (std::uint8_t b : node.descriptor) out += std::to_string(b) + " ";
    out += "\" }\n";
  }
  out += "   words:\n";
  for (const NodeRecord& node : spec.nodes) {
    if (node.is_leaf) {
      out += "      - { wordId:" + std::to_string(node.word) +
             ", nodeId:" + std::to_string(node.id) + " }\n";
    }
  }
  return out;
}

std::vector<std::uint8_t> Gzip(const std::string& text) { return GzipForTest(text); }

struct Sample {
  std::string name;
  std::vector<std::uint8_t> bytes;
};

std::vector<Sample> Samples() {
  TreeSpec spec = RandomTreeSpec(3, 3, 5, true, 1, 0.2);
  VocabularyPtr vocabulary = Build(spec);
  std::vector<Sample> samples;
  samples.push_back(
      {"small.txt", SerializeVocabulary(*vocabulary, VocabularyFormat::kOrbSlamText)});
  samples.push_back(
      {"small.bin", SerializeVocabulary(*vocabulary, VocabularyFormat::kOrbSlamBinary)});
  samples.push_back({"small.hbrb", SerializeVocabulary(*vocabulary, VocabularyFormat::kNative)});
  samples.push_back({"small.yml", ToBytes(DbowYaml(spec, false))});
  samples.push_back({"small3.yml", ToBytes(DbowYaml(spec, true))});
  samples.push_back({"small.yml.gz", Gzip(DbowYaml(spec, false))});
  samples.push_back({"small.fbow", HandmadeFbow()});
  samples.push_back({"small.dbow3", HandmadeDbow3(0)});
  return samples;
}

TEST(Corrupt, SamplesAreValid) {
  for (const Sample& sample : Samples()) {
    LoadedVocabulary loaded =
        ParseVocabulary(sample.bytes.data(), sample.bytes.size(), sample.name);
    EXPECT_GT(loaded.vocabulary->num_words(), 1u) << sample.name;
  }
  // The YAML variants hold the same tree as the native file.
  std::vector<Sample> samples = Samples();
  VocabularyPtr native = ParseOrNull(samples[2].bytes, "n");
  for (std::size_t i = 3; i <= 5; ++i) {
    VocabularyPtr yaml = ParseOrNull(samples[i].bytes, "y");
    ASSERT_NE(yaml, nullptr);
    EXPECT_EQ(yaml->checksum(), native->checksum()) << samples[i].name;
    ExpectSameTransforms(*native, *yaml, 4);
  }
}

TEST(Corrupt, GzippedFilesOfAnyFormat) {
  std::vector<Sample> samples = Samples();
  for (std::size_t i : {0, 1, 2}) {
    std::string raw(samples[i].bytes.begin(), samples[i].bytes.end());
    std::vector<std::uint8_t> packed = Gzip(raw);
    LoadedVocabulary plain = ParseVocabulary(samples[i].bytes.data(), samples[i].bytes.size(), "p");
    LoadedVocabulary unpacked = ParseVocabulary(packed.data(), packed.size(), "z");
    EXPECT_EQ(unpacked.format, plain.format);
    EXPECT_EQ(unpacked.vocabulary->checksum(), plain.vocabulary->checksum());
  }
  std::vector<std::uint8_t> bad = Gzip("not a vocabulary at all");
  EXPECT_THROW(ParseVocabulary(bad.data(), bad.size(), "bad.gz"), Error);
}

TEST(Corrupt, DirectoryIsNotAFile) {
  TempDir dir;
  try {
    LoadVocabulary(dir.path().string());
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kIo);
    EXPECT_NE(std::string(e.what()).find(dir.path().string()), std::string::npos);
  }
}

TEST(Corrupt, EmptyFile) {
  std::vector<std::uint8_t> empty;
  try {
    ParseVocabulary(empty.data(), 0, "empty.voc");
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kCorrupt);
    EXPECT_NE(std::string(e.what()).find("empty.voc"), std::string::npos);
  }
  std::uint8_t byte = 0;
  EXPECT_THROW(ReadOrbSlamText("", "e"), Error);
  EXPECT_THROW(ReadOrbSlamBinary(&byte, 0, "e"), Error);
  EXPECT_THROW(ReadYaml(&byte, 0, "e"), Error);
  EXPECT_THROW(ReadFbow(&byte, 0, "e"), Error);
  EXPECT_THROW(ReadDbow3(&byte, 0, "e"), Error);
}

TEST(Corrupt, TruncationAtEveryOffset) {
  for (const Sample& sample : Samples()) {
    SCOPED_TRACE(sample.name);
    const bool line_based = sample.name.find(".txt") != std::string::npos;
    for (std::size_t size = 0; size < sample.bytes.size(); ++size) {
      std::vector<std::uint8_t> cut(sample.bytes.begin(), sample.bytes.begin() + size);
      VocabularyPtr vocabulary = ParseOrNull(cut, sample.name.c_str());
      // Binary files have no valid prefix; a text file cut at a line end may be one.
      if (!line_based && sample.name.find(".yml") == std::string::npos) {
        EXPECT_EQ(vocabulary, nullptr) << "truncated to " << size << " bytes and accepted";
      }
      ExpectUsable(vocabulary);
    }
  }
}

TEST(Corrupt, FlippedBytes) {
  for (const Sample& sample : Samples()) {
    SCOPED_TRACE(sample.name);
    for (std::size_t at = 0; at < sample.bytes.size(); ++at) {
      for (std::uint8_t mask : {0x01, 0x10, 0x80, 0xff}) {
        std::vector<std::uint8_t> flipped = sample.bytes;
        flipped[at] ^= mask;
        ExpectUsable(ParseOrNull(flipped, sample.name.c_str()));
      }
    }
  }
}

TEST(Corrupt, WrongHeaders) {
  std::vector<Sample> samples = Samples();
  // ORB-SLAM binary: record size, k, L, scoring, weighting out of range.
  const std::vector<std::uint8_t>& bin = samples[1].bytes;
  for (std::size_t field : {4, 8, 12, 16, 20}) {
    std::vector<std::uint8_t> bad = bin;
    bad[field] = 0x7f;
    try {
      ReadOrbSlamBinary(bad.data(), bad.size(), "hdr.bin");
      ADD_FAILURE() << "field at " << field;
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kCorrupt);
      EXPECT_NE(std::string(e.what()).find("hdr.bin: offset"), std::string::npos);
    }
  }
  // FBoW: k, strides and sizes.
  const std::vector<std::uint8_t>& fbow = samples[6].bytes;
  for (std::size_t field : {8 + 56, 8 + 64, 8 + 72, 8 + 80, 8 + 88, 8 + 96, 8 + 112}) {
    std::vector<std::uint8_t> bad = fbow;
    bad[field + 3] = 0x40;
    EXPECT_THROW(ReadFbow(bad.data(), bad.size(), "hdr.fbow"), Error) << field;
  }
  std::vector<std::uint8_t> other_type = fbow;
  other_type[8 + 104] = 5;
  try {
    ReadFbow(other_type.data(), other_type.size(), "float.fbow");
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kUnsupported);
  }
  // DBoW3: bad flag, node count beyond the file, header ranges.
  const std::vector<std::uint8_t>& dbow3 = samples[7].bytes;
  for (std::size_t field : {8, 12, 13 + 3, 17, 21, 25}) {
    std::vector<std::uint8_t> bad = dbow3;
    bad[field] = 0x7f;
    EXPECT_THROW(ReadDbow3(bad.data(), bad.size(), "hdr.dbow3"), Error) << field;
  }
  // YAML without a vocabulary, with a bad descriptor, with a DBoW3 prefix of another type.
  std::string yaml(samples[3].bytes.begin(), samples[3].bytes.end());
  for (auto [from, to] :
       std::vector<std::pair<std::string, std::string>>{{"vocabulary:", "other:"},
                                                        {"descriptor:\"", "descriptor:\"1 "},
                                                        {"descriptor:\"", "descriptor:\"300 "},
                                                        {"k: 3", "k: 300"},
                                                        {"wordId:0,", "wordId:999,"},
                                                        {"nodeId:1,", "nodeId:1000,"},
                                                        {"weight:", "weight:\"x\" ,w:"}}) {
    std::string bad = yaml;
    bad.replace(bad.find(from), from.size(), to);
    try {
      ReadYaml(reinterpret_cast<const std::uint8_t*>(bad.data()), bad.size(), "bad.yml");
      ADD_FAILURE() << to;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("bad.yml"), std::string::npos) << e.what();
    }
  }
  std::string float_desc = std::string(samples[4].bytes.begin(), samples[4].bytes.end());
  float_desc.replace(float_desc.find("\"0 32 "), 6, "\"5 32 ");
  try {
    ReadYaml(reinterpret_cast<const std::uint8_t*>(float_desc.data()), float_desc.size(), "f.yml");
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kUnsupported);
  }
}

}  // namespace
}  // namespace hbrb::testing
