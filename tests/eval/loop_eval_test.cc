// Tests of the loop evaluation: ground-truth BMP parser, pose files, image
// order, PR curves and both real-data evaluations.
#include "hbrb/eval/loop_eval.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "hbrb/util/error.h"
#include "loops_test_util.h"
#include "test_support.h"

namespace hbrb {
namespace {

using testing::ErrorCodeOf;

void PutU32(std::vector<std::uint8_t>* out, std::size_t at, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) (*out)[at + static_cast<std::size_t>(i)] = (v >> (8 * i)) & 0xff;
}
void PutU16(std::vector<std::uint8_t>* out, std::size_t at, std::uint16_t v) {
  (*out)[at] = v & 0xff;
  (*out)[at + 1] = static_cast<std::uint8_t>(v >> 8);
}

// An 8-bit BMP of `rows` (row 0 first), palette {black, white, grey}, stored
// bottom-up unless `top_down`.
std::vector<std::uint8_t> MakeBmp(const std::vector<std::vector<std::uint8_t>>& rows,
                                  bool top_down) {
  const std::size_t height = rows.size();
  const std::size_t width = rows[0].size();
  const std::size_t stride = (width + 3) / 4 * 4;
  const std::size_t palette = 3;
  const std::size_t pixel_offset = 54 + 4 * palette;
  std::vector<std::uint8_t> bmp(pixel_offset + stride * height, 0);
  bmp[0] = 'B';
  bmp[1] = 'M';
  PutU32(&bmp, 2, static_cast<std::uint32_t>(bmp.size()));
  PutU32(&bmp, 10, static_cast<std::uint32_t>(pixel_offset));
  PutU32(&bmp, 14, 40);
  PutU32(&bmp, 18, static_cast<std::uint32_t>(width));
  const std::int32_t signed_height =
      top_down ? -static_cast<std::int32_t>(height) : static_cast<std::int32_t>(height);
  PutU32(&bmp, 22, static_cast<std::uint32_t>(signed_height));
  PutU16(&bmp, 26, 1);
  PutU16(&bmp, 28, 8);
  PutU32(&bmp, 46, static_cast<std::uint32_t>(palette));
  const std::uint8_t colours[3] = {0, 255, 100};
  for (std::size_t c = 0; c < palette; ++c) {
    for (int channel = 0; channel < 3; ++channel) {
      bmp[54 + 4 * c + static_cast<std::size_t>(channel)] = colours[c];
    }
  }
  for (std::size_t r = 0; r < height; ++r) {
    const std::size_t stored = top_down ? r : height - 1 - r;
    for (std::size_t c = 0; c < width; ++c) bmp[pixel_offset + stored * stride + c] = rows[r][c];
  }
  return bmp;
}

TEST(GroundTruthBmp, ParsesBothRowOrdersWithPadding) {
  // 5 columns: rows padded to 8 bytes. Index 2 (grey) is not white.
  const std::vector<std::vector<std::uint8_t>> rows = {
      {0, 0, 0, 0, 0}, {1, 0, 0, 0, 0}, {1, 1, 0, 0, 0}, {0, 2, 1, 0, 0}, {0, 0, 0, 1, 2}};
  for (bool top_down : {false, true}) {
    const std::vector<std::uint8_t> bmp = MakeBmp(rows, top_down);
    const LoopGroundTruth truth = ParseLoopGroundTruthBmp(bmp.data(), bmp.size(), "test.bmp");
    ASSERT_EQ(truth.size, 5);
    for (std::size_t r = 0; r < 5; ++r) {
      for (std::size_t c = 0; c < 5; ++c) {
        EXPECT_EQ(truth.IsLoop(r, c), rows[r][c] == 1) << r << "," << c << " top_down " << top_down;
      }
    }
    EXPECT_EQ(truth.positives(), 5u);
    EXPECT_EQ(truth.frames_with_loops(), 4u);
    EXPECT_FALSE(truth.HasLoop(0));
    EXPECT_FALSE(truth.IsLoop(7, 0));
  }
}

TEST(GroundTruthBmp, MalformedFilesGiveClearErrors) {
  const std::vector<std::vector<std::uint8_t>> rows = {{0, 1}, {1, 0}};
  const std::vector<std::uint8_t> good = MakeBmp(rows, false);
  std::string message;

  std::vector<std::uint8_t> truncated(good.begin(), good.end() - 3);
  EXPECT_EQ(
      ErrorCodeOf([&] { ParseLoopGroundTruthBmp(truncated.data(), truncated.size(), "t.bmp"); },
                  &message),
      ErrorCode::kCorrupt);
  EXPECT_NE(message.find("t.bmp"), std::string::npos) << message;

  std::vector<std::uint8_t> rgb = good;
  PutU16(&rgb, 28, 24);
  EXPECT_EQ(
      ErrorCodeOf([&] { ParseLoopGroundTruthBmp(rgb.data(), rgb.size(), "rgb.bmp"); }, &message),
      ErrorCode::kUnsupported);
  EXPECT_NE(message.find("offset 28"), std::string::npos) << message;

  std::vector<std::uint8_t> wide = MakeBmp({{0, 1, 0}, {1, 0, 0}}, false);
  EXPECT_EQ(
      ErrorCodeOf([&] { ParseLoopGroundTruthBmp(wide.data(), wide.size(), "w.bmp"); }, &message),
      ErrorCode::kCorrupt);
  EXPECT_NE(message.find("square"), std::string::npos) << message;

  std::vector<std::uint8_t> signature = good;
  signature[0] = 'X';
  EXPECT_EQ(
      ErrorCodeOf([&] { ParseLoopGroundTruthBmp(signature.data(), signature.size(), "s.bmp"); },
                  &message),
      ErrorCode::kCorrupt);

  std::vector<std::uint8_t> bad_index = good;
  bad_index[54 + 4 * 3] = 9;  // First pixel, beyond the 3 palette colours.
  EXPECT_EQ(
      ErrorCodeOf([&] { ParseLoopGroundTruthBmp(bad_index.data(), bad_index.size(), "i.bmp"); },
                  &message),
      ErrorCode::kCorrupt);
  EXPECT_NE(message.find("palette index"), std::string::npos) << message;
}

TEST(GroundTruthBmp, RealMatrixIsTheDocumentedOne) {
  HBRB_REQUIRE_DATA(path, "eval/rtabmap-loops/ground_truth.bmp");
  const LoopGroundTruth truth = ReadLoopGroundTruth(path.string());
  ASSERT_EQ(truth.size, 84);
  EXPECT_EQ(truth.positives(), 228u);
  std::size_t first_row = 84;
  for (std::size_t i = 0; i < 84; ++i) {
    for (std::size_t j = i; j < 84; ++j) EXPECT_FALSE(truth.IsLoop(i, j)) << i << "," << j;
    if (truth.HasLoop(i) && first_row == 84) first_row = i;
  }
  EXPECT_EQ(first_row, 40u);
  // The revisit starts where the walk started.
  EXPECT_TRUE(truth.IsLoop(40, 0));
}

TEST(PoseFile, ReadsTranslationsAndNamesBadLines) {
  HBRB_REQUIRE_DATA(path, "eval/kitti07/poses.txt");
  const std::vector<std::array<double, 3>> positions = ReadPoseTranslations(path.string());
  ASSERT_GE(positions.size(), 160u);
  for (double v : positions[0]) EXPECT_NEAR(v, 0, 1e-9);
  for (std::size_t i = 1; i < 160; ++i) {
    const double step =
        std::hypot(positions[i][0] - positions[i - 1][0], positions[i][1] - positions[i - 1][1],
                   positions[i][2] - positions[i - 1][2]);
    EXPECT_LT(step, 3.0) << "frame " << i;
  }

  testing::TempDir dir;
  const std::string bad = (dir.path() / "poses.txt").string();
  std::ofstream(bad) << "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 4 0 1 0 5\n";
  std::string message;
  EXPECT_EQ(ErrorCodeOf([&] { ReadPoseTranslations(bad); }, &message), ErrorCode::kCorrupt);
  EXPECT_NE(message.find("line 2"), std::string::npos) << message;
}

TEST(ImageOrder, NumberedNamesSortByNumber) {
  HBRB_REQUIRE_DATA(folder, "eval/rtabmap-loops/images");
  const std::vector<std::string> paths = ListImages({folder.string()});
  ASSERT_EQ(paths.size(), 84u);
  for (std::size_t i = 0; i < paths.size(); ++i) {
    EXPECT_EQ(std::filesystem::path(paths[i]).stem().string(), std::to_string(i + 1));
  }
  std::string message;
  EXPECT_EQ(ErrorCodeOf([&] { ListImages({"/nonexistent/folder"}); }, &message),
            ErrorCode::kNotFound);
}

TEST(PrCurve, RecallAtFullPrecisionAndPng) {
  std::vector<PrPoint> curve = {
      {0.9, 2, 2, 1.0, 0.2}, {0.5, 6, 6, 1.0, 0.6}, {0.3, 10, 8, 0.8, 0.8}, {1.5, 0, 0, 1.0, 0.0}};
  double threshold = -1;
  EXPECT_DOUBLE_EQ(RecallAtFullPrecision(curve, &threshold), 0.6);
  EXPECT_DOUBLE_EQ(threshold, 0.5);
  EXPECT_DOUBLE_EQ(RecallAtFullPrecision({{0.1, 4, 3, 0.75, 0.3}}), 0.0);

  testing::TempDir dir;
  const std::string path = (dir.path() / "pr.png").string();
  WritePrCurvePng(path, "test", {{"a", curve}, {"b", {}}});
  const cv::Mat image = cv::imread(path, cv::IMREAD_COLOR);
  ASSERT_FALSE(image.empty());
  EXPECT_EQ(image.cols, 800);
  EXPECT_EQ(image.rows, 600);
  std::string message;
  EXPECT_EQ(
      ErrorCodeOf([&] { WritePrCurvePng((dir.path() / "no/such/dir/pr.png").string(), "t", {}); },
                  &message),
      ErrorCode::kIo);
}

TEST(SequenceEval, RtabmapCurvesAreConsistent) {
  HBRB_REQUIRE_DATA(truth_path, "eval/rtabmap-loops/ground_truth.bmp");
  HBRB_REQUIRE_DATA(vocabulary_path, "interop/dbow3-k10L5/vocabulary.yml.gz");
  const LoopGroundTruth truth = ReadLoopGroundTruth(truth_path.string());
  const std::vector<Frame>& frames = testing::RtabmapFrames();
  SequenceEvalOptions options;
  options.thresholds = {0.3, 1.0};
  const SequenceEvalResult result =
      EvaluateLoopSequence(testing::InteropVocabulary(), frames, truth, options);
  EXPECT_EQ(result.frames, 84u);
  EXPECT_EQ(result.frames_with_loops, truth.frames_with_loops());
  std::size_t statuses = 0;
  for (std::size_t count : result.status_counts) statuses += count;
  EXPECT_EQ(statuses, 84u);
  EXPECT_EQ(result.status_counts[static_cast<int>(LoopStatus::kLoop)], result.detections);
  EXPECT_LE(result.true_positives, result.detections);
  EXPECT_GT(result.recall, 0.3);
  ASSERT_EQ(result.detector_curve.size(), 2u);
  // The 0.3 point is the default operating point.
  EXPECT_EQ(result.detector_curve[0].predictions, result.detections);
  EXPECT_EQ(result.detector_curve[0].true_positives, result.true_positives);

  ASSERT_FALSE(result.retrieval_curve.empty());
  for (std::size_t i = 1; i < result.retrieval_curve.size(); ++i) {
    EXPECT_LT(result.retrieval_curve[i].threshold, result.retrieval_curve[i - 1].threshold);
    EXPECT_GT(result.retrieval_curve[i].predictions, result.retrieval_curve[i - 1].predictions);
    EXPECT_GE(result.retrieval_curve[i].recall, result.retrieval_curve[i - 1].recall);
  }
  // Every frame with features past the exclusion retrieves something.
  std::size_t retrieving = 0;
  for (std::size_t i = options.detector.recent_exclusion + 1; i < frames.size(); ++i) {
    retrieving += frames[i].descriptors.empty() ? 0 : 1;
  }
  EXPECT_EQ(result.retrieval_curve.back().predictions, retrieving);
  EXPECT_GT(result.retrieval_recall_at_full_precision, 0.0);
}

TEST(PlaceRecognition, KittiEvenMapOddQueries) {
  HBRB_REQUIRE_DATA(folder, "eval/kitti07/image_0");
  HBRB_REQUIRE_DATA(poses, "eval/kitti07/poses.txt");
  HBRB_REQUIRE_DATA(vocabulary_path, "interop/dbow3-k10L5/vocabulary.yml.gz");
  std::vector<std::string> paths = ListImages({folder.string()});
  paths.resize(40);
  const std::vector<Frame> frames = ExtractFrames(paths, OrbOptions{}, 0);
  const std::vector<std::array<double, 3>> positions = ReadPoseTranslations(poses.string());
  PlaceRecognitionOptions options;
  const PlaceRecognitionResult result =
      EvaluatePlaceRecognition(*testing::InteropVocabulary(), frames, positions, options);
  EXPECT_EQ(result.map_frames, 20u);
  EXPECT_EQ(result.queries, 20u);
  EXPECT_GE(result.recall_at_n, result.recall_at_1);
  EXPECT_GT(result.recall_at_1, 0.7);
  EXPECT_LT(result.mean_top_distance, options.radius);

  // A radius below any frame spacing leaves no query with a positive.
  options.radius = 1e-6;
  EXPECT_EQ(
      EvaluatePlaceRecognition(*testing::InteropVocabulary(), frames, positions, options).queries,
      0u);
}

}  // namespace
}  // namespace hbrb
