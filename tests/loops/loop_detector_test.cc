// Tests of the loop detector: islands, temporal consistency, geometric
// verification, recent-frame exclusion and a real sequence.
#include "hbrb/loops/loop_detector.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <future>
#include <numeric>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <string>
#include <vector>

#include "hbrb/eval/loop_eval.h"
#include "hbrb/util/error.h"
#include "loops_test_util.h"
#include "test_support.h"

namespace hbrb {
namespace {

using testing::ErrorCodeOf;

IndexedFrame IndexFrame(const Vocabulary& vocabulary, Frame frame, int levelsup) {
  IndexedFrame indexed;
  indexed.frame = std::move(frame);
  BowVector bow;
  vocabulary.Transform(indexed.frame.descriptors.data(),
                       indexed.frame.descriptors.size() / kDescriptorBytes, &bow, &indexed.features,
                       levelsup);
  return indexed;
}

Frame FrameOfImage(const cv::Mat& gray) {
  OrbOptions orb;
  ImageFeatures features = ExtractOrb(gray.data, gray.cols, gray.rows, gray.step, orb);
  Frame frame;
  frame.descriptors = std::move(features.descriptors);
  frame.keypoints = std::move(features.keypoints);
  return frame;
}

TEST(Islands, GroupCloseIdsAndRankBySummedScore) {
  const std::vector<std::pair<EntryId, double>> results = {{20, 0.2}, {4, 0.3}, {1, 0.5}, {10, 0.9},
                                                           {24, 0.2}, {2, 0.4}, {22, 0.2}};
  const std::vector<Island> islands = ComputeIslands(results, 3, 1);
  ASSERT_EQ(islands.size(), 3u);
  EXPECT_EQ(islands[0].first, 1u);
  EXPECT_EQ(islands[0].last, 4u);
  EXPECT_EQ(islands[0].best, 1u);
  EXPECT_EQ(islands[0].size, 3u);
  EXPECT_NEAR(islands[0].score, 1.2, 1e-12);
  EXPECT_EQ(islands[1].first, 10u);
  EXPECT_EQ(islands[1].last, 10u);
  EXPECT_EQ(islands[2].first, 20u);
  EXPECT_EQ(islands[2].last, 24u);
  EXPECT_EQ(islands[2].size, 3u);

  // A gap of exactly `gap` splits; min_size drops the single result.
  const std::vector<Island> strict = ComputeIslands(results, 2, 2);
  ASSERT_EQ(strict.size(), 1u);
  EXPECT_EQ(strict[0].first, 1u);
  EXPECT_EQ(strict[0].last, 2u);
  EXPECT_TRUE(ComputeIslands({}, 3, 1).empty());
}

TEST(TemporalConsistency, CountsConsecutiveCloseIslands) {
  TemporalConsistency window(/*max_query_gap=*/2, /*max_island_distance=*/3);
  EXPECT_EQ(window.Update(10, 0, 2), 1);
  EXPECT_EQ(window.Update(11, 1, 3), 2);    // Overlaps.
  EXPECT_EQ(window.Update(12, 6, 6), 3);    // 3 away from [1, 3].
  EXPECT_EQ(window.Update(13, 10, 11), 1);  // 4 away: starts again.
  EXPECT_EQ(window.Update(15, 8, 9), 2);    // Query gap 2, island 1 below.
  EXPECT_EQ(window.Update(18, 8, 9), 1);    // Query gap 3 breaks it.
  window.Reset();
  EXPECT_EQ(window.count(), 0);
  EXPECT_EQ(window.Update(19, 8, 9), 1);
}

// Per query, scores of database entries: a revisit walking along the entries
// 30, 31, 32, ... under distractors that change from query to query. The
// revisit island must become consistent at the k-th query, the distractors never.
TEST(TemporalConsistency, SyntheticScoreSequenceFindsTheWalkingRevisit) {
  std::mt19937 random(7);
  std::uniform_int_distribution<int> distractor_id(0, 25);
  std::uniform_real_distribution<double> distractor_score(0.3, 0.6);
  const int k = 3;
  TemporalConsistency window(2, 3);
  int first_consistent = -1;
  for (int q = 0; q < 12; ++q) {
    std::vector<std::pair<EntryId, double>> scores;
    for (int d = 0; d < 4; ++d) {
      scores.emplace_back(static_cast<EntryId>(distractor_id(random) * 4),
                          distractor_score(random));
    }
    if (q >= 4) {  // The revisit starts at the fifth query.
      const EntryId centre = static_cast<EntryId>(30 + (q - 4));
      scores.emplace_back(centre, 0.9);
      scores.emplace_back(centre + 1, 0.5);
    }
    const std::vector<Island> islands = ComputeIslands(scores, 3, 1);
    ASSERT_FALSE(islands.empty());
    const int count =
        window.Update(static_cast<EntryId>(100 + q), islands[0].first, islands[0].last);
    if (q >= 4) {
      EXPECT_EQ(islands[0].best, static_cast<EntryId>(30 + (q - 4)));
    }
    if (count >= k && first_consistent < 0) first_consistent = q;
  }
  EXPECT_EQ(first_consistent, 4 + k - 1);
}

TEST(LoopDetector, RejectsInvalidOptionsFramesAndDatabases) {
  const VocabularyPtr vocabulary = Vocabulary::FromSpec(testing::FullTreeSpec(4, 3, 1), "test");
  std::string message;
  LoopDetectorOptions bad;
  bad.geometry.ratio = 0;
  EXPECT_EQ(ErrorCodeOf([&] { LoopDetector detector(vocabulary, bad); }, &message),
            ErrorCode::kInvalidArgument);
  EXPECT_NE(message.find("geometry.ratio"), std::string::npos) << message;
  LoopDetectorOptions not_a_number;
  not_a_number.min_normalized_score = std::nan("");
  EXPECT_EQ(ErrorCodeOf([&] { LoopDetector detector(vocabulary, not_a_number); }, &message),
            ErrorCode::kInvalidArgument);
  EXPECT_NE(message.find("min_normalized_score"), std::string::npos) << message;

  auto other = std::make_shared<PlaceStore>(vocabulary->checksum() + 1, vocabulary->scoring());
  EXPECT_EQ(ErrorCodeOf([&] { LoopDetector detector(vocabulary, {}, other); }, &message),
            ErrorCode::kInvalidArgument);

  LoopDetector detector(vocabulary);
  Frame torn;
  torn.descriptors.resize(33);
  EXPECT_EQ(ErrorCodeOf([&] { detector.Detect(torn); }, &message), ErrorCode::kInvalidArgument);
  EXPECT_NE(message.find("Frame.descriptors"), std::string::npos) << message;
  Frame without_keypoints;
  without_keypoints.descriptors = testing::RandomDescriptors(10, 3);
  EXPECT_EQ(ErrorCodeOf([&] { detector.Detect(without_keypoints); }, &message),
            ErrorCode::kInvalidArgument);
  EXPECT_NE(message.find("Frame.keypoints"), std::string::npos) << message;
  EXPECT_EQ(ErrorCodeOf([&] { detector.AttachGeometry(5, without_keypoints); }, &message),
            ErrorCode::kInvalidArgument);
}

class RealData : public ::testing::Test {
 protected:
  void SetUp() override {
    if (testing::DataPath("interop/dbow3-k10L5/vocabulary.yml.gz").empty() ||
        testing::DataPath("eval/rtabmap-loops/ground_truth.bmp").empty()) {
      GTEST_SKIP() << "shared data missing under " << testing::DataDir()
                   << " (interop/dbow3-k10L5, eval/rtabmap-loops; set HBRB_DATA_DIR)";
    }
    vocabulary_ = testing::InteropVocabulary();
  }
  VocabularyPtr vocabulary_;
};

// The warp used by the geometry tests: rotation, scale, shift and some perspective.
cv::Mat TestHomography() {
  const double angle = 12 * CV_PI / 180;
  const double scale = 0.9;
  cv::Mat h = (cv::Mat_<double>(3, 3) << scale * std::cos(angle), -scale * std::sin(angle), 40,
               scale * std::sin(angle), scale * std::cos(angle), -10, 1e-4, -5e-5, 1);
  return h;
}

TEST_F(RealData, GeometryAcceptsAnImageAndItsWarpedCopy) {
  HBRB_REQUIRE_DATA(image_path, "eval/rtabmap-loops/images/1.jpg");
  const cv::Mat image = cv::imread(image_path.string(), cv::IMREAD_GRAYSCALE);
  ASSERT_FALSE(image.empty());
  const cv::Mat h = TestHomography();
  cv::Mat warped;
  cv::warpPerspective(image, warped, h, image.size());
  GeometryOptions options;
  const IndexedFrame query = IndexFrame(*vocabulary_, FrameOfImage(warped), options.levelsup);
  const IndexedFrame stored = IndexFrame(*vocabulary_, FrameOfImage(image), options.levelsup);

  const std::vector<FeatureMatch> matches = MatchFeatures(query, stored, options);
  ASSERT_GE(matches.size(), options.min_inliers);
  std::size_t correct = 0;
  const cv::Mat h_inverse = h.inv();
  for (const FeatureMatch& m : matches) {
    EXPECT_LE(m.distance, options.max_hamming);
    const Keypoint& q = query.frame.keypoints[m.query];
    const Keypoint& s = stored.frame.keypoints[m.match];
    // Query pixels are warped; map them back into the original.
    cv::Mat p = h_inverse * (cv::Mat_<double>(3, 1) << q.x, q.y, 1);
    const double x = p.at<double>(0) / p.at<double>(2);
    const double y = p.at<double>(1) / p.at<double>(2);
    if (std::hypot(x - s.x, y - s.y) < 4) ++correct;
  }
  EXPECT_GT(correct, matches.size() / 2) << correct << " of " << matches.size();

  const GeometryResult result = VerifyGeometry(query, stored, options);
  EXPECT_TRUE(result.verified);
  EXPECT_GE(result.inliers, options.min_inliers);
  EXPECT_LE(result.inliers, result.matches);
  // x_match^T F x_query = 0 for true correspondences.
  cv::Mat f(3, 3, CV_64F, const_cast<double*>(result.fundamental.data()));
  std::vector<double> residuals;
  for (const FeatureMatch& m : matches) {
    const Keypoint& q = query.frame.keypoints[m.query];
    const Keypoint& s = stored.frame.keypoints[m.match];
    cv::Mat p = h_inverse * (cv::Mat_<double>(3, 1) << q.x, q.y, 1);
    if (std::hypot(p.at<double>(0) / p.at<double>(2) - s.x,
                   p.at<double>(1) / p.at<double>(2) - s.y) >= 4) {
      continue;
    }
    cv::Mat line = f * (cv::Mat_<double>(3, 1) << q.x, q.y, 1);
    const double distance =
        std::abs(line.at<double>(0) * s.x + line.at<double>(1) * s.y + line.at<double>(2)) /
        std::hypot(line.at<double>(0), line.at<double>(1));
    residuals.push_back(distance);
  }
  ASSERT_FALSE(residuals.empty());
  std::nth_element(residuals.begin(), residuals.begin() + residuals.size() / 2, residuals.end());
  EXPECT_LT(residuals[residuals.size() / 2], 3.0);
}

TEST_F(RealData, GeometryRejectsRandomPairings) {
  HBRB_REQUIRE_DATA(image_path, "eval/rtabmap-loops/images/1.jpg");
  const cv::Mat image = cv::imread(image_path.string(), cv::IMREAD_GRAYSCALE);
  cv::Mat warped;
  cv::warpPerspective(image, warped, TestHomography(), image.size());
  GeometryOptions options;
  const IndexedFrame stored = IndexFrame(*vocabulary_, FrameOfImage(image), options.levelsup);

  // The warped copy with its keypoints shuffled among its descriptors.
  Frame shuffled = FrameOfImage(warped);
  std::mt19937 random(11);
  std::shuffle(shuffled.keypoints.begin(), shuffled.keypoints.end(), random);
  const GeometryResult shuffled_result =
      VerifyGeometry(IndexFrame(*vocabulary_, shuffled, options.levelsup), stored, options);
  EXPECT_FALSE(shuffled_result.verified)
      << shuffled_result.inliers << " inliers of " << shuffled_result.matches;

  // Only the positions shuffled: the descriptors and angles still agree.
  Frame moved = FrameOfImage(warped);
  std::vector<std::size_t> order(moved.keypoints.size());
  std::iota(order.begin(), order.end(), 0);
  std::shuffle(order.begin(), order.end(), random);
  Frame original_positions = moved;
  for (std::size_t i = 0; i < order.size(); ++i) {
    moved.keypoints[i].x = original_positions.keypoints[order[i]].x;
    moved.keypoints[i].y = original_positions.keypoints[order[i]].y;
  }
  const GeometryResult moved_result =
      VerifyGeometry(IndexFrame(*vocabulary_, moved, options.levelsup), stored, options);
  EXPECT_GE(moved_result.matches, options.min_inliers);
  EXPECT_FALSE(moved_result.verified)
      << moved_result.inliers << " inliers of " << moved_result.matches;

  // A different place: the first frame of another data set.
  HBRB_REQUIRE_DATA(other_path, "eval/kitti07/image_0/000000.png");
  const GeometryResult other = VerifyGeometry(
      IndexFrame(*vocabulary_, testing::FrameFromFile(other_path.string()), options.levelsup),
      stored, options);
  EXPECT_FALSE(other.verified) << other.inliers << " inliers of " << other.matches;
}

TEST_F(RealData, RecentFramesAreNeverCandidates) {
  const std::vector<Frame>& frames = testing::RtabmapFrames();
  ASSERT_GE(frames.size(), 30u);
  LoopDetectorOptions options;
  options.recent_exclusion = 8;
  options.temporal_consistency = 1;
  options.verify_geometry = false;
  options.min_normalized_score = 0;
  LoopDetector detector(vocabulary_, options);
  LoopDetectorOptions open = options;
  open.recent_exclusion = 0;
  LoopDetector unrestricted(vocabulary_, open);
  std::size_t unrestricted_recent = 0;
  std::size_t with_candidates = 0;
  for (std::size_t i = 0; i < 30; ++i) {
    const LoopResult result = detector.Detect(frames[i], true);
    EXPECT_EQ(result.query_id, i);
    EXPECT_TRUE(result.added);
    if (i <= options.recent_exclusion) {
      EXPECT_EQ(result.status, LoopStatus::kTooEarly) << "frame " << i;
    } else if (!frames[i].descriptors.empty()) {
      ASSERT_TRUE(result.top_entry.has_value()) << "frame " << i;
      ++with_candidates;
      EXPECT_GT(i - *result.top_entry, options.recent_exclusion);
      // The detector's index scores exactly as the database does.
      BowVector bow;
      vocabulary_->Transform(frames[i].descriptors.data(),
                             frames[i].descriptors.size() / kDescriptorBytes, &bow);
      DatabaseQueryOptions query;
      query.max_results = 1;
      query.max_id = i - options.recent_exclusion;
      const std::vector<DatabaseQueryResult> expected = detector.database()->Query(bow, query);
      ASSERT_EQ(expected.size(), 1u);
      EXPECT_EQ(expected[0].entry, *result.top_entry);
      EXPECT_EQ(expected[0].score, result.top_score);
      EXPECT_GT(i - result.island_last, options.recent_exclusion);
    }
    const LoopResult open_result = unrestricted.Detect(frames[i], true);
    if (open_result.top_entry && i - *open_result.top_entry <= options.recent_exclusion) {
      ++unrestricted_recent;
    }
  }
  // Without the exclusion the best match is mostly a recent frame: the
  // exclusion is what keeps them out.
  EXPECT_GT(unrestricted_recent, 15u);
  EXPECT_GT(with_candidates, 15u);
}

TEST_F(RealData, SequenceFindsVerifiedLoopsOnlyAfterTheRevisitStarts) {
  const std::vector<Frame>& frames = testing::RtabmapFrames();
  HBRB_REQUIRE_DATA(truth_path, "eval/rtabmap-loops/ground_truth.bmp");
  const LoopGroundTruth truth = ReadLoopGroundTruth(truth_path.string());
  ASSERT_EQ(frames.size(), static_cast<std::size_t>(truth.size));
  LoopDetector detector(vocabulary_);
  std::size_t detections = 0;
  std::size_t correct = 0;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    Frame frame = frames[i];
    frame.timestamp = 100.0 + static_cast<double>(i);
    const LoopResult result = detector.Detect(frame, true);
    if (!result.detected()) continue;
    ++detections;
    // No frame before the 41st revisits anything.
    EXPECT_TRUE(truth.HasLoop(i)) << "loop reported at frame " << i << " with " << result.match;
    if (truth.IsLoop(i, result.match)) ++correct;
    EXPECT_GE(result.inliers, detector.options().geometry.min_inliers);
    EXPECT_GT(i - result.match, detector.options().recent_exclusion);
    EXPECT_GE(result.consistent_queries, detector.options().temporal_consistency);
    ASSERT_TRUE(result.match_timestamp.has_value());
    EXPECT_EQ(*result.match_timestamp, 100.0 + static_cast<double>(result.match));
    EXPECT_TRUE(std::any_of(result.fundamental.begin(), result.fundamental.end(),
                            [](double v) { return v != 0; }));
  }
  EXPECT_GE(detections, 1u);
  EXPECT_GE(static_cast<double>(correct), 0.9 * static_cast<double>(detections))
      << correct << " of " << detections << " reported loops are revisits";
  for (EntryId id = 0; id < frames.size(); ++id) {
    const auto geometry = detector.database()->Geometry(id);
    ASSERT_TRUE(geometry.has_value());
    if (frames[id].keypoints.empty()) {
      EXPECT_TRUE(geometry->empty());
      continue;
    }
    const Frame stored = DecodeFrameGeometry(*geometry, "entry");
    EXPECT_EQ(stored.descriptors, frames[id].descriptors);
    ASSERT_EQ(stored.keypoints.size(), frames[id].keypoints.size());
    EXPECT_EQ(stored.keypoints.back().x, frames[id].keypoints.back().x);
    EXPECT_EQ(stored.keypoints.back().octave, frames[id].keypoints.back().octave);
    EXPECT_EQ(stored.timestamp, 100.0 + static_cast<double>(id));
  }
  EXPECT_EQ(detector.attached_frames(), 0u);
  EXPECT_EQ(detector.database()->size(), frames.size());
}

TEST_F(RealData, DeferredDetectionAnswersAsDetectOnceTheFrameIsDurable) {
  const std::vector<Frame>& frames = testing::RtabmapFrames();
  ASSERT_GE(frames.size(), 60u);
  testing::TempDir dir;
  auto durable = PlaceStore::Create(dir.path().string(), "walk", vocabulary_->checksum(),
                                    vocabulary_->scoring());
  LoopDetector deferred(vocabulary_, {}, durable);
  LoopDetector plain(vocabulary_);
  std::size_t loops = 0;
  for (std::size_t i = 0; i < 60; ++i) {
    const LoopResult expected = plain.Detect(frames[i], true);
    std::promise<LoopResult> answered;
    deferred.DetectDeferred(frames[i], true,
                            [&](const LoopResult& result, std::exception_ptr failure) {
                              EXPECT_FALSE(failure);
                              answered.set_value(result);
                            });
    const LoopResult result = answered.get_future().get();
    EXPECT_EQ(result.status, expected.status) << i;
    EXPECT_EQ(result.query_id, expected.query_id) << i;
    EXPECT_TRUE(result.added);
    EXPECT_EQ(result.match, expected.match) << i;
    EXPECT_EQ(result.score, expected.score) << i;
    EXPECT_EQ(result.inliers, expected.inliers) << i;
    if (result.detected()) ++loops;
  }
  EXPECT_GE(loops, 1u);
  // Query only: answered at once, nothing added.
  bool answered_at_once = false;
  deferred.DetectDeferred(frames[60], false, [&](const LoopResult& result, std::exception_ptr) {
    answered_at_once = !result.added;
  });
  EXPECT_TRUE(answered_at_once);
  durable.reset();
  const std::vector<std::uint8_t> state = deferred.database()->Serialize();
  auto reopened = PlaceStore::Open(dir.path().string(), "walk");
  EXPECT_EQ(reopened->next_id(), 60u);
  EXPECT_EQ(reopened->Serialize(), state);
}

TEST_F(RealData, QueryWithoutAddLeavesTheDatabaseAlone) {
  const std::vector<Frame>& frames = testing::RtabmapFrames();
  LoopDetectorOptions options;
  options.recent_exclusion = 2;
  LoopDetector detector(vocabulary_, options);
  for (std::size_t i = 0; i < 5; ++i) detector.Detect(frames[i], true);
  const LoopResult result = detector.Detect(frames[10], false);
  EXPECT_FALSE(result.added);
  EXPECT_EQ(result.query_id, 5u);
  EXPECT_EQ(detector.database()->size(), 5u);
  // Geometry attached afterwards to an entry of the database.
  detector.AttachGeometry(0, frames[0]);
  std::string message;
  EXPECT_EQ(ErrorCodeOf([&] { detector.AttachGeometry(99, frames[0]); }, &message),
            ErrorCode::kNotFound);
}

TEST_F(RealData, ErasedEntriesStopBeingCandidates) {
  const std::vector<Frame>& frames = testing::RtabmapFrames();
  LoopDetectorOptions options;
  options.recent_exclusion = 0;
  options.temporal_consistency = 1;
  options.min_normalized_score = 0;
  LoopDetector detector(vocabulary_, options);
  for (std::size_t i = 0; i < 20; ++i) detector.Detect(frames[i], true);
  const Frame& query = frames[3];
  const LoopResult before = detector.Detect(query, false);
  ASSERT_TRUE(before.top_entry.has_value());
  EXPECT_EQ(*before.top_entry, 3u);  // The frame itself is in the database.
  EXPECT_TRUE(before.detected());
  detector.database()->Erase(3);
  const LoopResult after = detector.Detect(query, false);
  ASSERT_TRUE(after.top_entry.has_value());
  EXPECT_NE(*after.top_entry, 3u);
  EXPECT_NE(after.match, 3u);
  EXPECT_LT(after.top_score, before.top_score);
}

}  // namespace
}  // namespace hbrb

namespace hbrb {
namespace {

TEST(LoopDetectorOptionsCheck, BoundsEveryClientSettableCost) {
  LoopDetectorOptions options;
  EXPECT_NO_THROW(options.Check());
  const auto expect_refused = [](LoopDetectorOptions bad, const std::string& field) {
    std::string message;
    EXPECT_EQ(testing::ErrorCodeOf([&] { bad.Check(); }, &message), ErrorCode::kInvalidArgument)
        << field;
    EXPECT_NE(message.find(field), std::string::npos) << message;
  };
  LoopDetectorOptions bad = options;
  bad.max_results = std::size_t{1} << 63;
  expect_refused(bad, "max_results");
  bad = options;
  bad.geometry.orientation_bins = 25'000'000;
  expect_refused(bad, "geometry.orientation_bins");
  bad = options;
  bad.geometry.ransac_max_iterations = 2'000'000'000;
  expect_refused(bad, "geometry.ransac_max_iterations");
  bad = options;
  bad.geometry.levelsup = 1 << 30;
  expect_refused(bad, "geometry.levelsup");
  bad = options;
  bad.min_prior_score = std::numeric_limits<double>::infinity();
  expect_refused(bad, "min_prior_score");
  // The limits themselves are accepted.
  LoopDetectorOptions edge = options;
  edge.max_results = kMaxLoopResults;
  edge.geometry.orientation_bins = kMaxOrientationBins;
  edge.geometry.ransac_max_iterations = kMaxRansacIterations;
  EXPECT_NO_THROW(edge.Check());
}

TEST(LoopDetectorOptionsCheck, EqualityComparesEveryField) {
  const LoopDetectorOptions a;
  LoopDetectorOptions b;
  EXPECT_TRUE(a == b);
  b.geometry.ransac_confidence = 0.98;
  EXPECT_FALSE(a == b);
  b = a;
  b.verify_geometry = false;
  EXPECT_FALSE(a == b);
}

}  // namespace
}  // namespace hbrb
