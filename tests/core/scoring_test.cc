#include "hbrb/core/scoring.h"

#include <gtest/gtest.h>

#include <cfloat>
#include <cmath>
#include <random>

#include "hbrb/util/error.h"

namespace hbrb {
namespace {

// Two L1-normalised vectors sharing words 2 and 5.
const BowVector kA = {{1, 0.2}, {2, 0.3}, {5, 0.5}};
const BowVector kB = {{2, 0.4}, {5, 0.1}, {7, 0.5}};

TEST(ScoringTest, L1IsSumOfMinimaForNormalisedVectors) {
  // min(0.3, 0.4) + min(0.5, 0.1)
  EXPECT_NEAR(Score(kA, kB, ScoringType::kL1), 0.4, 1e-15);
}

TEST(ScoringTest, L2) {
  const double dot = 0.3 * 0.4 + 0.5 * 0.1;
  EXPECT_NEAR(Score(kA, kB, ScoringType::kL2), 1.0 - std::sqrt(1.0 - dot), 1e-15);
}

TEST(ScoringTest, ChiSquare) {
  const double expected = 2 * (0.3 * 0.4 / 0.7 + 0.5 * 0.1 / 0.6);
  EXPECT_NEAR(Score(kA, kB, ScoringType::kChiSquare), expected, 1e-15);
}

TEST(ScoringTest, KullbackLeiblerPenalisesWordsMissingFromTheSecond) {
  const double log_eps = std::log(DBL_EPSILON);
  const double expected =
      0.2 * (std::log(0.2) - log_eps) + 0.3 * std::log(0.3 / 0.4) + 0.5 * std::log(0.5 / 0.1);
  EXPECT_NEAR(Score(kA, kB, ScoringType::kKL), expected, 1e-12);
}

TEST(ScoringTest, Bhattacharyya) {
  EXPECT_NEAR(Score(kA, kB, ScoringType::kBhattacharyya),
              std::sqrt(0.3 * 0.4) + std::sqrt(0.5 * 0.1), 1e-15);
}

TEST(ScoringTest, DotProduct) {
  EXPECT_NEAR(Score(kA, kB, ScoringType::kDotProduct), 0.3 * 0.4 + 0.5 * 0.1, 1e-15);
}

TEST(ScoringTest, SelfScoreIsOneWhereTheTypeDefinesIt) {
  BowVector l2 = kA;
  NormalizeForScoring(&l2, ScoringType::kL2);
  EXPECT_NEAR(Score(kA, kA, ScoringType::kL1), 1.0, 1e-15);
  EXPECT_NEAR(Score(l2, l2, ScoringType::kL2), 1.0, 1e-7);
  EXPECT_NEAR(Score(kA, kA, ScoringType::kChiSquare), 1.0, 1e-15);
  EXPECT_NEAR(Score(kA, kA, ScoringType::kBhattacharyya), 1.0, 1e-15);
  EXPECT_NEAR(Score(kA, kA, ScoringType::kKL), 0.0, 1e-15);
}

TEST(ScoringTest, DisjointVectorsScoreZero) {
  const BowVector c = {{3, 0.5}, {4, 0.5}};
  for (ScoringType type : {ScoringType::kL1, ScoringType::kL2, ScoringType::kChiSquare,
                           ScoringType::kBhattacharyya, ScoringType::kDotProduct}) {
    EXPECT_EQ(Score(kA, c, type), 0.0) << ScoringName(type);
  }
  EXPECT_EQ(Score({}, {}, ScoringType::kL1), 0.0);
}

TEST(ScoringTest, BranchFreeMergeEqualsPlainMergeBitForBit) {
  std::mt19937 rng(3);
  for (int trial = 0; trial < 50; ++trial) {
    BowVector a, b;
    for (WordId w = 0; w < 3000; ++w) {
      if (rng() % 3 == 0) a.push_back({w, (rng() % 1000 + 1) / 1000.0});
      if (rng() % 3 == 0) b.push_back({w, (rng() % 1000 + 1) / 1000.0});
    }
    NormalizeForScoring(&a, ScoringType::kL1);
    NormalizeForScoring(&b, ScoringType::kL1);
    double plain = 0;
    for (std::size_t i = 0, j = 0; i < a.size() && j < b.size();) {
      if (a[i].word == b[j].word) {
        plain += std::fabs(a[i].value - b[j].value) - std::fabs(a[i].value) - std::fabs(b[j].value);
        ++i;
        ++j;
      } else if (a[i].word < b[j].word) {
        ++i;
      } else {
        ++j;
      }
    }
    EXPECT_EQ(Score(a, b, ScoringType::kL1), -plain / 2.0);
  }
}

TEST(ScoringTest, UnknownTypeIsAnError) {
  EXPECT_THROW(Score(kA, kB, static_cast<ScoringType>(9)), Error);
}

TEST(ScoringTest, NamesRoundTrip) {
  for (int i = 0; i < 6; ++i) {
    EXPECT_EQ(static_cast<int>(ParseScoring(ScoringName(static_cast<ScoringType>(i)))), i);
  }
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(static_cast<int>(ParseWeighting(WeightingName(static_cast<WeightingType>(i)))), i);
  }
  EXPECT_THROW(ParseScoring("l3"), Error);
}

}  // namespace
}  // namespace hbrb
