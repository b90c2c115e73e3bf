// Tests of the vocabulary evaluation.
#include "hbrb/eval/evaluate.h"

#include <gtest/gtest.h>

#include "hbrb/features/features.h"
#include "hbrb/train/train.h"
#include "test_support.h"

namespace hbrb {
namespace {

TEST(Evaluate, TruePairsRepeatMoreThanRandomPairs) {
  HBRB_REQUIRE_DATA(folder, "train/bsds500");
  std::vector<std::string> images = ListImages({folder.string()});
  ASSERT_GE(images.size(), 16u);
  const std::vector<std::string> training(images.begin(), images.begin() + 10);
  const std::vector<std::string> held_out(images.begin() + 10, images.begin() + 16);
  TrainOptions train;
  train.k = 8;
  train.L = 3;
  const TrainResult trained =
      TrainVocabulary(ExtractTrainingSet(training, OrbOptions(), 2, nullptr), train);

  EvalOptions options;
  options.random_pairs = 5000;
  options.threads = 2;
  const EvalSet set = PrepareEvalSet(held_out, {}, options);
  EXPECT_EQ(set.originals.num_images(), 6u);
  EXPECT_EQ(set.revisits.num_images(), 6u);
  ASSERT_GT(set.true_pairs.size(), 100u);
  EXPECT_EQ(set.random_pairs.size(), 5000u);
  // Deterministic revisits.
  const EvalSet again = PrepareEvalSet(held_out, {}, options);
  EXPECT_EQ(again.true_pairs, set.true_pairs);
  EXPECT_EQ(again.revisits.descriptors, set.revisits.descriptors);

  const EvalResult r = EvaluateVocabulary(*trained.vocabulary, set, options);
  EXPECT_EQ(r.words, trained.vocabulary->num_words());
  EXPECT_GT(r.mean_distortion, 10.0);
  EXPECT_LT(r.mean_distortion, 128.0);
  ASSERT_EQ(r.level_repeatability.size(), 3u);
  for (std::size_t d = 0; d < 3; ++d) {
    EXPECT_GT(r.level_repeatability[d], r.level_collision[d]) << "depth " << d + 1;
    if (d > 0) {
      EXPECT_LE(r.level_repeatability[d], r.level_repeatability[d - 1]);
    }
  }
  EXPECT_EQ(r.level_repeatability.back(), r.word_repeatability);
  EXPECT_GT(r.occupancy_entropy_bits, 1.0);
  EXPECT_GE(r.recall_at_5, r.recall_at_1);
  EXPECT_GE(r.mrr, r.recall_at_1);
  EXPECT_GT(r.recall_at_10, 0.5);  // Six images; the original is nearly always found.
  EXPECT_EQ(r.queries, 6u);
  EXPECT_EQ(r.database, 6u);
}

}  // namespace
}  // namespace hbrb
