// Real DBoW2 and DBoW3 vocabularies and images from the shared data.
#include <algorithm>
#include <filesystem>
#include <map>
#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "formats_test_util.h"
#include "io_testing_gzip.h"

namespace hbrb::testing {
namespace {

std::size_t CountOccurrences(const std::string& text, const std::string& needle) {
  std::size_t count = 0;
  for (std::size_t at = text.find(needle); at != std::string::npos;
       at = text.find(needle, at + needle.size())) {
    ++count;
  }
  return count;
}

// ORB descriptors of every image of a folder, packed, one vector per image.
std::vector<std::vector<std::uint8_t>> ImageDescriptors(const std::filesystem::path& folder) {
  std::vector<std::filesystem::path> images;
  for (const auto& entry : std::filesystem::directory_iterator(folder)) {
    images.push_back(entry.path());
  }
  std::sort(images.begin(), images.end());
  cv::Ptr<cv::ORB> orb = cv::ORB::create(1000, 1.2f, 8, 31, 0, 2, cv::ORB::HARRIS_SCORE, 31, 20);
  std::vector<std::vector<std::uint8_t>> out;
  for (const auto& path : images) {
    cv::Mat image = cv::imread(path.string(), cv::IMREAD_GRAYSCALE);
    if (image.empty()) continue;
    std::vector<cv::KeyPoint> keypoints;
    cv::Mat descriptors;
    orb->detectAndCompute(image, cv::noArray(), keypoints, descriptors);
    EXPECT_EQ(descriptors.cols, 32) << path;
    EXPECT_GT(descriptors.rows, 100) << path;
    std::vector<std::uint8_t> packed(descriptors.rows * 32);
    for (int r = 0; r < descriptors.rows; ++r) {
      std::copy(descriptors.ptr<std::uint8_t>(r), descriptors.ptr<std::uint8_t>(r) + 32,
                packed.begin() + r * 32);
    }
    out.push_back(std::move(packed));
  }
  return out;
}

struct InteropCase {
  int k;
  int L;
  std::size_t image_count;
};

void CheckInterop(const InteropCase& c, const std::filesystem::path& file,
                  const std::filesystem::path& images) {
  LoadedVocabulary loaded = LoadVocabulary(file.string());
  const Vocabulary& vocabulary = *loaded.vocabulary;
  EXPECT_EQ(loaded.format, VocabularyFormat::kYaml);
  EXPECT_EQ(vocabulary.k(), c.k);
  EXPECT_EQ(vocabulary.L(), c.L);
  EXPECT_EQ(vocabulary.scoring(), ScoringType::kL1);
  EXPECT_EQ(vocabulary.weighting(), WeightingType::kTfIdf);
  // Counts from the text itself: one "parentId" per node but the root, one
  // "wordId" per word ("nodeId" appears in both lists).
  std::vector<std::uint8_t> gz = ReadFileBytes(file.string());
  std::string text = GunzipForTest(gz);
  const std::size_t nodes = CountOccurrences(text, "parentId:");
  const std::size_t words = CountOccurrences(text, "wordId:");
  EXPECT_EQ(CountOccurrences(text, "nodeId:"), nodes + words);
  EXPECT_EQ(vocabulary.num_nodes(), nodes + 1);
  EXPECT_EQ(vocabulary.num_words(), words);

  std::vector<std::vector<std::uint8_t>> descriptors = ImageDescriptors(images);
  ASSERT_EQ(descriptors.size(), c.image_count);

  std::vector<std::uint8_t> text_file =
      SerializeVocabulary(vocabulary, VocabularyFormat::kOrbSlamText);
  VocabularyPtr from_text =
      ParseVocabulary(text_file.data(), text_file.size(), "converted.txt").vocabulary;
  EXPECT_EQ(from_text->num_nodes(), vocabulary.num_nodes());
  const bool ids_kept = IsOrbSlamOrdered(vocabulary.ToSpec());
  EXPECT_TRUE(ids_kept) << "DBoW2 writes its own order";
  for (const auto& image : descriptors) {
    const std::size_t n = image.size() / 32;
    BowVector bow, bow_text;
    FeatureVector fv, fv_text;
    vocabulary.Transform(image.data(), n, &bow, &fv, 2);
    from_text->Transform(image.data(), n, &bow_text, &fv_text, 2);
    ASSERT_FALSE(bow.empty());
    double sum = 0;
    for (const BowEntry& entry : bow) sum += entry.value;
    EXPECT_NEAR(sum, 1.0, 1e-9);
    // Same words, feature grouping and values: the text keeps every weight.
    EXPECT_EQ(bow, bow_text);
    EXPECT_EQ(fv, fv_text);
  }
  // The binary format (f32 weights) keeps the words too.
  std::vector<std::uint8_t> bin_file =
      SerializeVocabulary(vocabulary, VocabularyFormat::kOrbSlamBinary);
  VocabularyPtr from_bin =
      ParseVocabulary(bin_file.data(), bin_file.size(), "converted.bin").vocabulary;
  for (const auto& image : descriptors) {
    BowVector bow, bow_bin;
    vocabulary.Transform(image.data(), image.size() / 32, &bow);
    from_bin->Transform(image.data(), image.size() / 32, &bow_bin);
    ASSERT_EQ(bow.size(), bow_bin.size());
    for (std::size_t i = 0; i < bow.size(); ++i) {
      EXPECT_EQ(bow[i].word, bow_bin[i].word);
      EXPECT_NEAR(bow[i].value, bow_bin[i].value, 1e-6 * bow[i].value);
    }
  }
  // And back through text again: byte-identical.
  EXPECT_EQ(SerializeVocabulary(*from_text, VocabularyFormat::kOrbSlamText), text_file);
}

TEST(Interop, Dbow2SmallVocabulary) {
  HBRB_REQUIRE_DATA(file, "interop/dbow2-k9L3/small_voc.yml.gz");
  HBRB_REQUIRE_DATA(images, "interop/dbow2-k9L3/images");
  CheckInterop({9, 3, 4}, file, images);
}

TEST(Interop, Dbow3Vocabulary) {
  HBRB_REQUIRE_DATA(file, "interop/dbow3-k10L5/vocabulary.yml.gz");
  HBRB_REQUIRE_DATA(images, "interop/dbow3-k10L5/images");
  CheckInterop({10, 5, 10}, file, images);
}

// Our YAML reader agrees with OpenCV's FileStorage on every field.
void CompareWithFileStorage(const std::filesystem::path& file) {
  std::string text = GunzipForTest(ReadFileBytes(file.string()));
  TreeSpec spec = ReadYaml(reinterpret_cast<const std::uint8_t*>(text.data()), text.size(), "y");
  cv::FileStorage storage(text, cv::FileStorage::READ | cv::FileStorage::MEMORY);
  ASSERT_TRUE(storage.isOpened());
  cv::FileNode vocabulary = storage["vocabulary"];
  EXPECT_EQ(static_cast<int>(vocabulary["k"]), spec.k);
  EXPECT_EQ(static_cast<int>(vocabulary["L"]), spec.L);
  EXPECT_EQ(static_cast<int>(vocabulary["scoringType"]), static_cast<int>(spec.scoring));
  EXPECT_EQ(static_cast<int>(vocabulary["weightingType"]), static_cast<int>(spec.weighting));
  cv::FileNode nodes = vocabulary["nodes"];
  ASSERT_EQ(nodes.size(), spec.nodes.size());
  std::size_t i = 0;
  for (auto it = nodes.begin(); it != nodes.end(); ++it, ++i) {
    const NodeRecord& node = spec.nodes[i];
    ASSERT_EQ(static_cast<int>((*it)["nodeId"]), static_cast<int>(node.id));
    ASSERT_EQ(static_cast<int>((*it)["parentId"]), static_cast<int>(node.parent));
    ASSERT_EQ(static_cast<double>((*it)["weight"]), node.weight) << node.id;
    std::string descriptor = static_cast<std::string>((*it)["descriptor"]);
    std::string ours;
    if (descriptor.rfind("0 32 ", 0) == 0) ours = "0 32 ";
    for (std::uint8_t b : node.descriptor) ours += std::to_string(b) + " ";
    ASSERT_EQ(descriptor, ours);
  }
  cv::FileNode words = vocabulary["words"];
  std::size_t leaves = 0;
  for (const NodeRecord& node : spec.nodes) leaves += node.is_leaf;
  ASSERT_EQ(words.size(), leaves);
  std::map<int, std::size_t> index_of;
  for (std::size_t n = 0; n < spec.nodes.size(); ++n) index_of[spec.nodes[n].id] = n;
  for (auto it = words.begin(); it != words.end(); ++it) {
    const int id = static_cast<int>((*it)["nodeId"]);
    ASSERT_EQ(index_of.count(id), 1u);
    const NodeRecord& node = spec.nodes[index_of[id]];
    ASSERT_TRUE(node.is_leaf);
    ASSERT_EQ(static_cast<int>(node.word), static_cast<int>((*it)["wordId"]));
  }
}

TEST(Interop, YamlReaderAgreesWithOpenCv) {
  HBRB_REQUIRE_DATA(dbow2, "interop/dbow2-k9L3/small_voc.yml.gz");
  HBRB_REQUIRE_DATA(dbow3, "interop/dbow3-k10L5/vocabulary.yml.gz");
  CompareWithFileStorage(dbow2);
  CompareWithFileStorage(dbow3);
}

TEST(Interop, PlainYamlEqualsGzipped) {
  HBRB_REQUIRE_DATA(file, "interop/dbow2-k9L3/small_voc.yml.gz");
  std::vector<std::uint8_t> gz = ReadFileBytes(file.string());
  std::string text = GunzipForTest(gz);
  VocabularyPtr plain =
      ParseVocabulary(reinterpret_cast<const std::uint8_t*>(text.data()), text.size(), "plain.yml")
          .vocabulary;
  VocabularyPtr packed = LoadVocabulary(file.string()).vocabulary;
  EXPECT_EQ(plain->checksum(), packed->checksum());
}

// Their file read and written back by our YAML writer gives their bytes.
TEST(Interop, YamlWriterReproducesDbow2File) {
  HBRB_REQUIRE_DATA(file, "interop/dbow2-k9L3/small_voc.yml.gz");
  const std::string theirs = GunzipForTest(ReadFileBytes(file.string()));
  LoadedVocabulary loaded = LoadVocabulary(file.string());
  EXPECT_TRUE(loaded.gzipped);
  EXPECT_EQ(WriteYaml(*loaded.vocabulary), theirs);
}

// DBoW3's variant differs from DBoW2's only by the "0 32 " descriptor prefix
// and the missing "---" line; our writer writes DBoW2's, which both read.
TEST(Interop, YamlWriterReproducesDbow3FileUpToItsPrefix) {
  HBRB_REQUIRE_DATA(file, "interop/dbow3-k10L5/vocabulary.yml.gz");
  std::string theirs = GunzipForTest(ReadFileBytes(file.string()));
  std::string expected;
  expected.reserve(theirs.size());
  for (std::size_t at = 0; at < theirs.size();) {
    const std::size_t next = theirs.find("descriptor:\"0 32 ", at);
    if (next == std::string::npos) {
      expected.append(theirs, at, std::string::npos);
      break;
    }
    expected.append(theirs, at, next - at).append("descriptor:\"");
    at = next + std::string("descriptor:\"0 32 ").size();
  }
  ASSERT_EQ(expected.rfind("%YAML:1.0\nvocabulary:", 0), 0u);
  expected.insert(std::string("%YAML:1.0\n").size(), "---\n");
  VocabularyPtr vocabulary = LoadVocabulary(file.string()).vocabulary;
  EXPECT_EQ(CountOccurrences(theirs, "descriptor:\"0 32 "), vocabulary->num_nodes() - 1);
  EXPECT_EQ(WriteYaml(*vocabulary), expected);
}

// Every format keeps the identity and the transforms of the real vocabularies.
TEST(Interop, EveryFormatKeepsTheIdentityOfRealVocabularies) {
  HBRB_REQUIRE_DATA(dbow2, "interop/dbow2-k9L3/small_voc.yml.gz");
  HBRB_REQUIRE_DATA(dbow3, "interop/dbow3-k10L5/vocabulary.yml.gz");
  HBRB_REQUIRE_DATA(images, "interop/dbow2-k9L3/images");
  std::vector<std::vector<std::uint8_t>> descriptors = ImageDescriptors(images);
  for (const auto& file : {dbow2, dbow3}) {
    VocabularyPtr original = LoadVocabulary(file.string()).vocabulary;
    for (VocabularyFormat format : {VocabularyFormat::kNative, VocabularyFormat::kOrbSlamText,
                                    VocabularyFormat::kOrbSlamBinary, VocabularyFormat::kYaml,
                                    VocabularyFormat::kFbow, VocabularyFormat::kDbow3}) {
      SCOPED_TRACE(file.string() + " as " + FormatName(format));
      std::vector<std::uint8_t> bytes = SerializeVocabulary(*original, format, true);
      VocabularyPtr loaded = ParseVocabulary(bytes.data(), bytes.size(), "converted").vocabulary;
      EXPECT_EQ(loaded->checksum(), original->checksum());
      for (const auto& image : descriptors) {
        BowVector a, b;
        FeatureVector fa, fb;
        original->Transform(image.data(), image.size() / 32, &a, &fa, 1);
        loaded->Transform(image.data(), image.size() / 32, &b, &fb, 1);
        ASSERT_EQ(a.size(), b.size());
        for (std::size_t i = 0; i < a.size(); ++i) {
          ASSERT_EQ(a[i].word, b[i].word);
          ASSERT_NEAR(a[i].value, b[i].value, 1e-6 * a[i].value);
        }
        EXPECT_EQ(fa, fb);
      }
    }
  }
}

}  // namespace
}  // namespace hbrb::testing
