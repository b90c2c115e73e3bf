// Random bag-of-words vectors shaped like an image's (distinct words, sorted,
// tf-idf-like values) for the place database's tests and benchmarks.
#pragma once

#include <algorithm>
#include <cstddef>
#include <random>
#include <string>
#include <vector>

#include "hbrb/core/scoring.h"
#include "hbrb/core/types.h"
#include "hbrb/util/error.h"

namespace hbrb::testing {

// What RandomBow draws: each word's value is a term count (1 + a geometric
// draw) times an idf drawn uniformly in [min_idf, max_idf).
struct RandomBowShape {
  std::size_t words_per_vector = 900;      // Distinct words in a vector.
  WordId vocabulary_words = 700'000;       // Words are drawn uniformly below this.
  double extra_count_p = 0.7;              // The geometric draw's success probability, (0, 1].
  double min_idf = 2;                      // Lowest idf, > 0.
  double max_idf = 12;                     // Highest idf (excluded), above min_idf.
  ScoringType scoring = ScoringType::kL1;  // What the vector is normalised for.

  // Throws Error (kInvalidArgument) naming the field at fault.
  void Check() const {
    auto fail = [](const std::string& what) {
      throw Error(ErrorCode::kInvalidArgument, "RandomBowShape: " + what);
    };
    if (vocabulary_words == 0) fail("vocabulary_words must be at least 1");
    if (words_per_vector > vocabulary_words) {
      fail("words_per_vector " + std::to_string(words_per_vector) + " exceeds vocabulary_words " +
           std::to_string(vocabulary_words));
    }
    if (!(extra_count_p > 0 && extra_count_p <= 1)) fail("extra_count_p must be in (0, 1]");
    if (!(min_idf > 0 && max_idf > min_idf)) fail("idfs must satisfy 0 < min_idf < max_idf");
  }
};

// A vector of `shape`, drawn from `random` (any standard engine).
template <typename Random>
BowVector RandomBow(Random& random, const RandomBowShape& shape = {}) {
  shape.Check();
  std::uniform_int_distribution<WordId> word(0, shape.vocabulary_words - 1);
  std::vector<WordId> words;
  words.reserve(shape.words_per_vector);
  while (words.size() < shape.words_per_vector) {
    for (std::size_t i = words.size(); i < shape.words_per_vector; ++i) {
      words.push_back(word(random));
    }
    std::sort(words.begin(), words.end());
    words.erase(std::unique(words.begin(), words.end()), words.end());
  }
  std::geometric_distribution<int> extra_count(shape.extra_count_p);
  std::uniform_real_distribution<double> idf(shape.min_idf, shape.max_idf);
  BowVector bow(words.size());
  for (std::size_t i = 0; i < words.size(); ++i) {
    const double count = 1 + extra_count(random);
    bow[i] = {words[i], count * idf(random)};
  }
  NormalizeForScoring(&bow, shape.scoring);
  return bow;
}

}  // namespace hbrb::testing
