// Small files written byte by byte from the format descriptions, for the
// readers that have no writer, and the text reader's details.
#include <algorithm>
#include <cstring>
#include <string>
#include <vector>

#include "formats_test_util.h"

namespace hbrb::testing {
namespace {

class Bytes {
 public:
  Bytes& U8(std::uint8_t v) {
    data_.push_back(v);
    return *this;
  }
  Bytes& U16(std::uint16_t v) { return Little(v, 2); }
  Bytes& U32(std::uint32_t v) { return Little(v, 4); }
  Bytes& I32(std::int32_t v) { return Little(static_cast<std::uint32_t>(v), 4); }
  Bytes& U64(std::uint64_t v) { return Little(v, 8); }
  Bytes& F32(float v) {
    std::uint32_t bits;
    std::memcpy(&bits, &v, 4);
    return U32(bits);
  }
  Bytes& F64(double v) {
    std::uint64_t bits;
    std::memcpy(&bits, &v, 8);
    return U64(bits);
  }
  Bytes& Raw(const Descriptor& d) {
    data_.insert(data_.end(), d.begin(), d.end());
    return *this;
  }
  Bytes& Zeros(std::size_t n) {
    data_.insert(data_.end(), n, 0);
    return *this;
  }
  std::size_t size() const { return data_.size(); }
  std::vector<std::uint8_t>& data() { return data_; }

 private:
  Bytes& Little(std::uint64_t v, int n) {
    for (int i = 0; i < n; ++i) data_.push_back(static_cast<std::uint8_t>(v >> (8 * i)));
    return *this;
  }
  std::vector<std::uint8_t> data_;
};

Descriptor Filled(std::uint8_t first, std::uint8_t rest) {
  Descriptor d;
  d.fill(rest);
  d[0] = first;
  return d;
}

// The tree of both hand-made files: the root has a leaf A and an internal
// node B; B has the leaves B1 and B2.
const Descriptor kA = Filled(0x00, 0x00);
const Descriptor kB = Filled(0xff, 0xff);
const Descriptor kB1 = Filled(0x0f, 0xff);
const Descriptor kB2 = [] {
  Descriptor d = Filled(0xff, 0xff);
  d[kDescriptorBytes - 1] = 0xfe;
  return d;
}();

}  // namespace

// A .fbow file for that tree, k = 2. Exposed for the corruption tests.
std::vector<std::uint8_t> HandmadeFbow() {
  constexpr std::uint64_t kDescWp = 32, kFeatureOff = 8, kChildOff = 8 + 2 * 32;
  constexpr std::uint64_t kBlockWp = kChildOff + 2 * 8;
  Bytes file;
  file.U64(55824124);
  file.Zeros(50);  // Descriptor name.
  file.Zeros(2);   // Padding.
  file.U32(8).U32(2).Zeros(4).U64(kDescWp).U64(kBlockWp).U64(kFeatureOff).U64(kChildOff);
  file.U64(2 * kBlockWp).I32(0).I32(32).U32(2).Zeros(4);
  EXPECT_EQ(file.size(), 128u);
  // Block 0, the root: child A (word 1, weight 0.5), child B (block 1).
  file.U16(2).U16(0).U32(0).Raw(kA).Raw(kB);
  file.U32(0x80000000u | 1).F32(0.5f).U32(1).F32(0.0f);
  // Block 1: B1 (word 0, weight 1.25), B2 (word 2, weight 0).
  file.U16(2).U16(0).U32(2).Raw(kB1).Raw(kB2);
  file.U32(0x80000000u | 0).F32(1.25f).U32(0x80000000u | 2).F32(0.0f);
  EXPECT_EQ(file.size(), 128u + 2 * kBlockWp);
  return file.data();
}

// A .dbow3 file for that tree, written in DBoW3's stack order.
std::vector<std::uint8_t> HandmadeDbow3(std::uint8_t compressed = 0) {
  Bytes file;
  file.U64(88877711233ull).U8(compressed).U32(5);
  file.I32(2).I32(2).I32(1).I32(2);  // k, L, L2_NORM, IDF.
  auto record = [&](std::uint32_t id, std::uint32_t parent, double weight, const Descriptor& d) {
    file.U32(id).U32(parent).F64(weight).I32(32).I32(1).I32(0).Raw(d);
  };
  record(1, 0, 0.75, kA);
  record(2, 0, 0.0, kB);
  record(3, 2, 2.5, kB1);
  record(4, 2, 0.125, kB2);
  file.U32(3);
  file.U32(0).U32(3);
  file.U32(1).U32(1);
  file.U32(2).U32(4);
  return file.data();
}

namespace {

TEST(Handmade, FbowReaderBuildsTheTree) {
  std::vector<std::uint8_t> file = HandmadeFbow();
  TreeSpec spec = ReadFbow(file.data(), file.size(), "hand.fbow");
  EXPECT_EQ(spec.k, 2);
  EXPECT_EQ(spec.L, 2);
  ASSERT_EQ(spec.nodes.size(), 4u);
  // DBoW2 numbering: the root's children 1, 2, then B's children 3, 4.
  EXPECT_EQ(spec.nodes[0].id, 1u);
  EXPECT_EQ(spec.nodes[0].descriptor, kA);
  EXPECT_TRUE(spec.nodes[0].is_leaf);
  EXPECT_EQ(spec.nodes[0].word, 1u);
  EXPECT_EQ(spec.nodes[0].weight, 0.5);
  EXPECT_EQ(spec.nodes[1].descriptor, kB);
  EXPECT_FALSE(spec.nodes[1].is_leaf);
  EXPECT_EQ(spec.nodes[2].parent, spec.nodes[1].id);
  EXPECT_EQ(spec.nodes[2].descriptor, kB1);
  EXPECT_EQ(spec.nodes[2].word, 0u);
  EXPECT_EQ(spec.nodes[2].weight, 1.25);
  EXPECT_EQ(spec.nodes[3].descriptor, kB2);
  EXPECT_EQ(spec.nodes[3].word, 2u);

  LoadedVocabulary loaded = ParseVocabulary(file.data(), file.size(), "hand.fbow");
  EXPECT_EQ(loaded.format, VocabularyFormat::kFbow);
  EXPECT_EQ(loaded.vocabulary->num_words(), 3u);
  std::vector<std::uint8_t> queries;
  for (const Descriptor* d : {&kA, &kB1, &kB2}) queries.insert(queries.end(), d->begin(), d->end());
  WordId words[3];
  loaded.vocabulary->Quantize(queries.data(), 3, words);
  EXPECT_EQ(words[0], 1u);
  EXPECT_EQ(words[1], 0u);
  EXPECT_EQ(words[2], 2u);
}

TEST(Handmade, Dbow3ReaderBuildsTheTree) {
  std::vector<std::uint8_t> file = HandmadeDbow3();
  TreeSpec spec = ReadDbow3(file.data(), file.size(), "hand.dbow3");
  EXPECT_EQ(spec.k, 2);
  EXPECT_EQ(spec.L, 2);
  EXPECT_EQ(spec.scoring, ScoringType::kL2);
  EXPECT_EQ(spec.weighting, WeightingType::kIdf);
  ASSERT_EQ(spec.nodes.size(), 4u);
  EXPECT_EQ(spec.nodes[0].id, 1u);
  EXPECT_TRUE(spec.nodes[0].is_leaf);
  EXPECT_EQ(spec.nodes[0].word, 1u);
  EXPECT_EQ(spec.nodes[0].weight, 0.75);
  EXPECT_FALSE(spec.nodes[1].is_leaf);
  EXPECT_EQ(spec.nodes[2].parent, 2u);
  EXPECT_EQ(spec.nodes[2].word, 0u);
  EXPECT_EQ(spec.nodes[2].weight, 2.5);
  EXPECT_EQ(spec.nodes[3].word, 2u);
  EXPECT_EQ(spec.nodes[3].descriptor, kB2);

  LoadedVocabulary loaded = ParseVocabulary(file.data(), file.size(), "hand.dbow3");
  EXPECT_EQ(loaded.format, VocabularyFormat::kDbow3);
  EXPECT_EQ(loaded.vocabulary->num_words(), 3u);
  EXPECT_EQ(loaded.vocabulary->word_weight(0), 2.5);
}

TEST(Handmade, CompressedDbow3IsUnsupported) {
  std::vector<std::uint8_t> file = HandmadeDbow3(1);
  try {
    ParseVocabulary(file.data(), file.size(), "packed.dbow3");
    ADD_FAILURE() << "compressed file accepted";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kUnsupported);
    EXPECT_NE(std::string(e.what()).find("compressed .dbow3 is not supported"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("packed.dbow3"), std::string::npos);
  }
}

const char kSmallText[] =
    "2 2  0 0\n"
    "0 1 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0.5\n"
    "0 0 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 "
    "255 255 255 255 255 255 255 255 255 255 0\n"
    "2 1 15 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 "
    "255 255 255 255 255 255 255 255 255 255 1.25\n"
    "2 1 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 255 "
    "255 255 255 255 255 255 255 255 255 254 1e-05\n";

TEST(Handmade, TextReaderNumbersNodesAndWordsByLine) {
  TreeSpec spec = ReadOrbSlamText(kSmallText, "small.txt");
  EXPECT_EQ(spec.k, 2);
  EXPECT_EQ(spec.L, 2);
  ASSERT_EQ(spec.nodes.size(), 4u);
  EXPECT_EQ(spec.nodes[0].word, 0u);
  EXPECT_EQ(spec.nodes[2].id, 3u);
  EXPECT_EQ(spec.nodes[2].parent, 2u);
  EXPECT_EQ(spec.nodes[2].word, 1u);
  EXPECT_EQ(spec.nodes[2].descriptor, kB1);
  EXPECT_EQ(spec.nodes[3].word, 2u);
  EXPECT_EQ(spec.nodes[3].weight, 1e-05);
  EXPECT_EQ(spec.nodes[3].descriptor, kB2);
}

TEST(Handmade, TextReaderIgnoresBlankLinesAndMakesNoPhantom) {
  std::string text = kSmallText;
  TreeSpec with_newline = ReadOrbSlamText(text, "a");
  TreeSpec without = ReadOrbSlamText(text.substr(0, text.size() - 1), "b");
  std::string spaced = text;
  spaced.insert(spaced.find('\n') + 1, "\n   \n");
  spaced += "\n\n";
  TreeSpec blank_lines = ReadOrbSlamText(spaced, "c");
  std::string crlf;
  for (char c : text) {
    if (c == '\n') crlf += '\r';
    crlf += c;
  }
  TreeSpec windows = ReadOrbSlamText(crlf, "d");
  for (const TreeSpec* spec : {&with_newline, &without, &blank_lines, &windows}) {
    ExpectSameSpec(*spec, with_newline);
  }
  EXPECT_EQ(with_newline.nodes.size(), 4u);
}

TEST(Handmade, TextHeaderRanges) {
  std::string body = std::string(kSmallText).substr(std::string(kSmallText).find('\n'));
  for (const char* header :
       {"21 2  0 0", "2 0  0 0", "2 11  0 0", "2 2  6 0", "2 2  0 4", "-1 2  0 0", "2 2  0",
        "2 2 0 0 0", "2 2 x 0", "99999999999999999999 2 0 0"}) {
    try {
      ReadOrbSlamText(header + body, "h.txt");
      ADD_FAILURE() << "header accepted: " << header;
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kCorrupt);
      EXPECT_NE(std::string(e.what()).find("h.txt: line 1"), std::string::npos) << e.what();
    }
  }
  for (const char* header : {"0 1  0 0", "20 10  5 3"}) {
    TreeSpec spec = ReadOrbSlamText(header + body, "h.txt");
    EXPECT_EQ(spec.nodes.size(), 4u);
  }
}

TEST(Handmade, TextErrorsNameTheLine) {
  struct Case {
    std::string from, to;
    int line;
  };
  const Case cases[] = {
      {"15 255", "256 255", 4},   // Byte out of range.
      {"2 1 15", "7 1 15", 4},    // Parent not an earlier node.
      {"2 1 15", "1 1 15", 4},    // Parent is a leaf.
      {"0 0 255", "0 2 255", 3},  // Leaf flag.
      {"1.25", "1.25x", 4},       // Bad weight.
      {"1.25", "nan", 4},         // Not finite.
      {"1.25", "1.25 7", 4},      // Extra field.
      {"254 1e-05", "254", 5},    // Missing weight.
  };
  for (const Case& c : cases) {
    std::string text = kSmallText;
    std::size_t at = text.find(c.from);
    ASSERT_NE(at, std::string::npos);
    text.replace(at, c.from.size(), c.to);
    try {
      ReadOrbSlamText(text, "bad.txt");
      ADD_FAILURE() << "accepted: " << c.to;
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kCorrupt);
      EXPECT_NE(std::string(e.what()).find("bad.txt: line " + std::to_string(c.line)),
                std::string::npos)
          << e.what();
    }
  }
}

std::string Repeat(const std::string& part, int times) {
  std::string out;
  for (int i = 0; i < times; ++i) out += part;
  return out;
}

TEST(Handmade, YamlErrorsNameTheLine) {
  const std::string yaml =
      "%YAML:1.0\n---\nvocabulary:\n   k: 2\n   L: 1\n   scoringType: 0\n"
      "   weightingType: 0\n   nodes:\n"
      "      - { nodeId:1, parentId:0, weight:0.5,\n"
      "          descriptor:\"" +
      Repeat("200 ", 32) +
      "\" }\n"
      "      - { nodeId:2, parentId:0, weight:1.,\n"
      "          descriptor:\"1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20 21 22 23 24 25 "
      "26 27 28 29 30 31 32 \" }\n"
      "   words:\n      - { wordId:0, nodeId:1 }\n      - { wordId:1, nodeId:2 }\n";
  struct Case {
    std::string from, to;
    int line;
  };
  const Case cases[] = {
      {Repeat("200 ", 32), "", 9},
      {"weight:1.", "weight:1.x", 11},
      {"weight:1.", "weight:.Inf", 11},
      {"nodeId:2 }", "nodeId:7 }", 15},
      {"k: 2", "k: two", 4},
      {"L: 1", "L: 11", 5},
      {"nodeId:2, parentId:0", "nodeId:2 parentId:0", 11},
      {"   words:", "   words: 5", 13},
  };
  for (const Case& c : cases) {
    std::string text = yaml;
    if (!c.from.empty()) text.replace(text.find(c.from), c.from.size(), c.to);
    try {
      ReadYaml(reinterpret_cast<const std::uint8_t*>(text.data()), text.size(), "bad.yml");
      ADD_FAILURE() << "accepted: " << c.to;
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kCorrupt);
      EXPECT_NE(std::string(e.what()).find("bad.yml: line " + std::to_string(c.line)),
                std::string::npos)
          << e.what();
    }
  }
  const std::string& valid = yaml;
  TreeSpec spec = ReadYaml(reinterpret_cast<const std::uint8_t*>(valid.data()), valid.size(), "ok");
  ASSERT_EQ(spec.nodes.size(), 2u);
  EXPECT_EQ(spec.nodes[0].descriptor[31], 200);
  EXPECT_EQ(spec.nodes[1].descriptor[31], 32);
  EXPECT_EQ(spec.nodes[1].word, 1u);
}

TEST(Handmade, BinaryReaderChecksSizes) {
  VocabularyPtr vocabulary =
      Build(RoundWeightsFor(FullTreeSpec(3, 2, 9), VocabularyFormat::kOrbSlamBinary));
  std::vector<std::uint8_t> file =
      SerializeVocabulary(*vocabulary, VocabularyFormat::kOrbSlamBinary);
  ASSERT_EQ(file.size(), 24u + 12 * 41);
  EXPECT_EQ(file[4], 41);
  // The ORB-SLAM loader's duplicated last record, or any trailing byte.
  std::vector<std::uint8_t> longer = file;
  longer.insert(longer.end(), file.end() - 41, file.end());
  EXPECT_THROW(ReadOrbSlamBinary(longer.data(), longer.size(), "long.bin"), Error);
  longer.resize(file.size() + 1);
  EXPECT_THROW(ReadOrbSlamBinary(longer.data(), longer.size(), "long.bin"), Error);
  // A node count far beyond the file size is rejected before any allocation.
  std::vector<std::uint8_t> huge = file;
  huge[0] = huge[1] = huge[2] = huge[3] = 0xff;
  try {
    ReadOrbSlamBinary(huge.data(), huge.size(), "huge.bin");
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("huge.bin: offset"), std::string::npos) << e.what();
  }
  std::vector<std::uint8_t> bad_leaf = file;
  bad_leaf[24 + 40] = 2;
  try {
    ReadOrbSlamBinary(bad_leaf.data(), bad_leaf.size(), "leaf.bin");
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("leaf.bin: offset 64"), std::string::npos) << e.what();
  }
}

TEST(Handmade, DetectsEveryFormat) {
  VocabularyPtr vocabulary = Build(FullTreeSpec(2, 2, 3));
  for (VocabularyFormat format : {VocabularyFormat::kNative, VocabularyFormat::kOrbSlamText,
                                  VocabularyFormat::kOrbSlamBinary}) {
    std::vector<std::uint8_t> bytes = SerializeVocabulary(*vocabulary, format);
    EXPECT_EQ(DetectFormat(bytes.data(), std::min<std::size_t>(bytes.size(), 16), "x"), format);
  }
  std::vector<std::uint8_t> fbow = HandmadeFbow();
  EXPECT_EQ(DetectFormat(fbow.data(), 16, "x"), VocabularyFormat::kFbow);
  std::vector<std::uint8_t> dbow3 = HandmadeDbow3();
  EXPECT_EQ(DetectFormat(dbow3.data(), 16, "x"), VocabularyFormat::kDbow3);
  std::string yaml = "%YAML:1.0\n---\nvocabulary:\n";
  EXPECT_EQ(DetectFormat(reinterpret_cast<const std::uint8_t*>(yaml.data()), 16, "x"),
            VocabularyFormat::kYaml);
  std::string junk = "hello world, not a vocabulary";
  EXPECT_THROW(DetectFormat(reinterpret_cast<const std::uint8_t*>(junk.data()), 16, "x"), Error);
  EXPECT_THROW(DetectFormat(nullptr, 0, "x"), Error);
}

// The writers against the byte layouts of docs/formats.md, on the hand-made
// tree of the files above.

TEST(HandmadeWriters, FbowWriterWritesTheHandmadeFile) {
  std::vector<std::uint8_t> file = HandmadeFbow();
  VocabularyPtr tree = ParseVocabulary(file.data(), file.size(), "hand.fbow").vocabulary;
  std::vector<std::uint8_t> written = WriteFbow(*tree);
  ASSERT_EQ(written.size(), file.size());
  // The descriptor name (FBoW fills it; the hand-made file leaves it empty).
  EXPECT_EQ(std::string(reinterpret_cast<const char*>(written.data() + 8)), "orb");
  std::fill(written.begin() + 8, written.begin() + 8 + 50, 0);
  EXPECT_EQ(written, file);
}

TEST(HandmadeWriters, Dbow3WriterWritesTheHandmadeFile) {
  std::vector<std::uint8_t> file = HandmadeDbow3();
  VocabularyPtr tree = ParseVocabulary(file.data(), file.size(), "hand.dbow3").vocabulary;
  EXPECT_EQ(WriteDbow3(*tree), file);
}

TEST(HandmadeWriters, YamlWriterWritesOpenCvLayout) {
  std::vector<std::uint8_t> file = HandmadeDbow3();
  VocabularyPtr tree = ParseVocabulary(file.data(), file.size(), "hand.dbow3").vocabulary;
  auto bytes = [](const Descriptor& d) {
    std::string out;
    for (std::uint8_t b : d) out += std::to_string(b) + " ";
    return out;
  };
  const std::string expected =
      "%YAML:1.0\n---\nvocabulary:\n   k: 2\n   L: 2\n   scoringType: 1\n"
      "   weightingType: 2\n   nodes:\n"
      "      - { nodeId:1, parentId:0, weight:7.5000000000000000e-01,\n"
      "          descriptor:\"" +
      bytes(kA) +
      "\" }\n"
      "      - { nodeId:2, parentId:0, weight:0.,\n"
      "          descriptor:\"" +
      bytes(kB) +
      "\" }\n"
      "      - { nodeId:3, parentId:2, weight:2.5000000000000000e+00,\n"
      "          descriptor:\"" +
      bytes(kB1) +
      "\" }\n"
      "      - { nodeId:4, parentId:2, weight:1.2500000000000000e-01,\n"
      "          descriptor:\"" +
      bytes(kB2) +
      "\" }\n"
      "   words:\n"
      "      - { wordId:0, nodeId:3 }\n"
      "      - { wordId:1, nodeId:1 }\n"
      "      - { wordId:2, nodeId:4 }\n";
  EXPECT_EQ(WriteYaml(*tree), expected);
}

// FBoW's trainer stores a feature index as the word id of a leaf made from a
// node of at most k descriptors, so ids are not 0..W-1.
std::vector<std::uint8_t> FbowWithFeatureIndexWords() {
  std::vector<std::uint8_t> file = HandmadeFbow();
  constexpr std::size_t kBlocks = 128, kBlockWp = 8 + 2 * 32 + 2 * 8, kChildOff = 8 + 2 * 32;
  auto set_word = [&](std::size_t block, std::size_t child, std::uint32_t word) {
    const std::uint32_t ref = 0x80000000u | word;
    std::memcpy(file.data() + kBlocks + block * kBlockWp + kChildOff + child * 8, &ref, 4);
  };
  set_word(0, 0, 399162);  // A
  set_word(1, 0, 17);      // B1
  set_word(1, 1, 398472);  // B2
  return file;
}

TEST(Handmade, FbowTrainerWordIdsAreRenumberedInOrder) {
  std::vector<std::uint8_t> file = FbowWithFeatureIndexWords();
  TreeSpec spec = ReadFbow(file.data(), file.size(), "trainer.fbow");
  ASSERT_EQ(spec.nodes.size(), 4u);
  // Ascending stored ids: B1 (17) -> 0, B2 (398472) -> 1, A (399162) -> 2.
  EXPECT_EQ(spec.nodes[0].descriptor, kA);
  EXPECT_EQ(spec.nodes[0].word, 2u);
  EXPECT_EQ(spec.nodes[2].descriptor, kB1);
  EXPECT_EQ(spec.nodes[2].word, 0u);
  EXPECT_EQ(spec.nodes[3].descriptor, kB2);
  EXPECT_EQ(spec.nodes[3].word, 1u);
  EXPECT_EQ(spec.nodes[0].weight, 0.5);
  EXPECT_EQ(spec.nodes[2].weight, 1.25);
  LoadedVocabulary loaded = ParseVocabulary(file.data(), file.size(), "trainer.fbow");
  ASSERT_EQ(loaded.vocabulary->num_words(), 3u);
  std::vector<std::uint8_t> queries;
  for (const Descriptor* d : {&kA, &kB1, &kB2}) queries.insert(queries.end(), d->begin(), d->end());
  WordId words[3];
  loaded.vocabulary->Quantize(queries.data(), 3, words);
  EXPECT_EQ(words[0], 2u);
  EXPECT_EQ(words[1], 0u);
  EXPECT_EQ(words[2], 1u);
  EXPECT_EQ(loaded.vocabulary->word_weight(2), 0.5);
  // Written back, the file carries the new ids and reads as the same tree.
  std::vector<std::uint8_t> again = WriteFbow(*loaded.vocabulary);
  EXPECT_EQ(ParseVocabulary(again.data(), again.size(), "again.fbow").vocabulary->checksum(),
            loaded.vocabulary->checksum());
}

TEST(Handmade, FbowRepeatedWordIdsBecomeDistinctWords) {
  std::vector<std::uint8_t> file = HandmadeFbow();
  constexpr std::size_t kBlocks = 128, kBlockWp = 8 + 2 * 32 + 2 * 8, kChildOff = 8 + 2 * 32;
  const std::uint32_t ref = 0x80000000u | 5;
  for (std::size_t child : {0u, 1u}) {
    std::memcpy(file.data() + kBlocks + kBlockWp + kChildOff + child * 8, &ref, 4);
  }
  TreeSpec spec = ReadFbow(file.data(), file.size(), "repeated.fbow");
  // Stored ids 1 (A), 5 (B1), 5 (B2): A 0, then B1 and B2 in reading order.
  EXPECT_EQ(spec.nodes[0].word, 0u);
  EXPECT_EQ(spec.nodes[2].word, 1u);
  EXPECT_EQ(spec.nodes[3].word, 2u);
  EXPECT_NO_THROW(Vocabulary::FromSpec(spec, "repeated.fbow"));
}

}  // namespace
}  // namespace hbrb::testing
