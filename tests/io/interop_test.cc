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
    // Same words and feature grouping; values differ only by the text file's
    // 6-digit weights.
    ASSERT_EQ(bow.size(), bow_text.size());
    for (std::size_t i = 0; i < bow.size(); ++i) {
      EXPECT_EQ(bow[i].word, bow_text[i].word);
      EXPECT_NEAR(bow[i].value, bow_text[i].value, 1e-5 * bow[i].value);
    }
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

}  // namespace
}  // namespace hbrb::testing
