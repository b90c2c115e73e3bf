// Tests of ORB extraction, image lists and descriptor files.
#include "hbrb/features/features.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "hbrb/io/io.h"
#include "hbrb/train/descriptor_file.h"
#include "hbrb/util/error.h"
#include "test_support.h"

namespace hbrb {
namespace {

namespace fs = std::filesystem;

TrainingSet SmallSet() {
  TrainingSet set;
  const std::vector<std::uint8_t> a = testing::RandomDescriptors(5, 1);
  const std::vector<std::uint8_t> b = testing::RandomDescriptors(3, 2);
  set.AddImage(a.data(), 5, "first.png");
  set.AddImage(b.data(), 0, "empty.png");
  set.AddImage(b.data(), 3, "third.png");
  return set;
}

using testing::ErrorCodeOf;

TEST(DescriptorFile, RoundTrips) {
  testing::TempDir dir;
  const TrainingSet set = SmallSet();
  const std::string path = (dir.path() / "set.desc").string();
  WriteDescriptorFile(path, set);
  const TrainingSet back = ReadDescriptorFile(path);
  EXPECT_EQ(back.descriptors, set.descriptors);
  EXPECT_EQ(back.image_offsets, set.image_offsets);
  EXPECT_EQ(back.image_names, set.image_names);
}

TEST(DescriptorFile, CorruptFilesGiveClearErrors) {
  const TrainingSet set = SmallSet();
  const std::vector<std::uint8_t> good = SerializeDescriptorFile(set);
  std::string message;

  std::vector<std::uint8_t> flipped = good;
  flipped[good.size() - 40] ^= 0x10;  // A descriptor byte.
  EXPECT_EQ(
      ErrorCodeOf([&] { ParseDescriptorFile(flipped.data(), flipped.size(), "x.desc"); }, &message),
      ErrorCode::kCorrupt);
  EXPECT_NE(message.find("x.desc"), std::string::npos) << message;
  EXPECT_NE(message.find("checksum"), std::string::npos) << message;

  for (std::size_t cut : {std::size_t{0}, std::size_t{10}, good.size() / 2, good.size() - 1}) {
    EXPECT_EQ(ErrorCodeOf([&] { ParseDescriptorFile(good.data(), cut, "cut.desc"); }, &message),
              ErrorCode::kCorrupt)
        << cut;
    EXPECT_NE(message.find("cut.desc"), std::string::npos) << message;
  }
  std::vector<std::uint8_t> magic = good;
  magic[0] = 'X';
  EXPECT_EQ(
      ErrorCodeOf([&] { ParseDescriptorFile(magic.data(), magic.size(), "m.desc"); }, &message),
      ErrorCode::kCorrupt);
  EXPECT_NE(message.find("magic"), std::string::npos) << message;

  testing::TempDir dir;
  const std::string path = (dir.path() / "broken.desc").string();
  std::ofstream(path, std::ios::binary)
      .write(reinterpret_cast<const char*>(flipped.data()),
             static_cast<std::streamsize>(flipped.size()));
  EXPECT_EQ(ErrorCodeOf([&] { ReadDescriptorFile(path); }, &message), ErrorCode::kCorrupt);
  EXPECT_NE(message.find(path), std::string::npos) << message;
}

TEST(ImageList, EmptyFolderIsAnError) {
  testing::TempDir dir;
  std::ofstream(dir.path() / "notes.txt") << "not an image\n";
  std::string message;
  fs::create_directory(dir.path() / "empty");
  EXPECT_EQ(ErrorCodeOf([&] { ListImages({(dir.path() / "empty").string()}); }, &message),
            ErrorCode::kNotFound);
  EXPECT_NE(message.find("no images"), std::string::npos) << message;
  EXPECT_EQ(ErrorCodeOf([&] { ListImages({(dir.path() / "missing").string()}); }, &message),
            ErrorCode::kNotFound);
}

TEST(ImageList, FoldersAndListFiles) {
  HBRB_REQUIRE_DATA(folder, "train/bsds500");
  const std::vector<std::string> all = ListImages({folder.string()});
  ASSERT_GE(all.size(), 3u);
  EXPECT_TRUE(std::is_sorted(all.begin(), all.end(), NaturalLess));
  testing::TempDir dir;
  const fs::path list = dir.path() / "list.txt";
  std::ofstream(list) << "# two images\n" << all[0] << "\n\n" << all[1] << "\n";
  EXPECT_EQ(ListImages({list.string()}), (std::vector<std::string>{all[0], all[1]}));
}

TEST(Orb, ExtractsFromARealImage) {
  HBRB_REQUIRE_DATA(folder, "train/bsds500");
  const std::string image = ListImages({folder.string()})[0];
  OrbOptions options;
  const ImageFeatures plain = ExtractOrbFromFile(image, options);
  EXPECT_GT(plain.keypoints.size(), 200u);
  EXPECT_LE(plain.keypoints.size(), 1000u);
  EXPECT_EQ(plain.descriptors.size(), plain.keypoints.size() * 32);

  options.distribute = true;
  const ImageFeatures spread = ExtractOrbFromFile(image, options);
  EXPECT_GT(spread.keypoints.size(), 200u);
  EXPECT_LE(spread.keypoints.size(), 1000u);
  EXPECT_EQ(spread.descriptors.size(), spread.keypoints.size() * 32);
  int max_octave = 0;
  for (const Keypoint& kp : spread.keypoints) max_octave = std::max(max_octave, kp.octave);
  EXPECT_GE(max_octave, 3);

  options.max_features = 100;
  options.distribute = false;
  EXPECT_LE(ExtractOrbFromFile(image, options).keypoints.size(), 100u);
}

TEST(Orb, UnreadableImagesAreSkippedByName) {
  HBRB_REQUIRE_DATA(folder, "train/bsds500");
  testing::TempDir dir;
  const std::string bad = (dir.path() / "broken.jpg").string();
  std::ofstream(bad) << "this is not a jpeg";
  const std::string good = ListImages({folder.string()})[0];
  ExtractionReport report;
  const TrainingSet set = ExtractTrainingSet({good, bad, good}, OrbOptions(), 2, &report);
  EXPECT_EQ(set.num_images(), 2u);
  EXPECT_EQ(report.images_used, 2u);
  ASSERT_EQ(report.skipped.size(), 1u);
  EXPECT_NE(report.skipped[0].find("broken.jpg"), std::string::npos) << report.skipped[0];
  EXPECT_EQ(report.descriptors, set.size());
  EXPECT_EQ(set.image_names[0], good);
}

}  // namespace
}  // namespace hbrb
