// The vocabulary the server answers with, swappable while calls run.
#pragma once

#include <memory>
#include <mutex>
#include <string>
#include <utility>

#include "hbrb/core/vocabulary.h"
#include "hbrb/io/io.h"

namespace hbrb::server {

struct ServedVocabulary {
  VocabularyPtr vocabulary;                             // The tree.
  VocabularyFormat format = VocabularyFormat::kNative;  // Format it was read from.
  std::string source;                                   // File path or "job:<id>".
  TreeStats stats;                                      // Computed once at load.
};
using ServedVocabularyPtr = std::shared_ptr<const ServedVocabulary>;

ServedVocabularyPtr MakeServedVocabulary(VocabularyPtr vocabulary, VocabularyFormat format,
                                         std::string source);

// Holds the served vocabulary. A call takes its own reference with Get() and
// keeps using it to the end, so a Swap never changes a call in flight.
class VocabularyHolder {
 public:
  explicit VocabularyHolder(ServedVocabularyPtr initial) : current_(std::move(initial)) {}
  ServedVocabularyPtr Get() const {
    std::lock_guard lock(mutex_);
    return current_;
  }
  // Installs `next` and returns the vocabulary it replaces.
  ServedVocabularyPtr Swap(ServedVocabularyPtr next) {
    std::lock_guard lock(mutex_);
    std::swap(current_, next);
    return next;
  }

 private:
  mutable std::mutex mutex_;
  ServedVocabularyPtr current_;
};

}  // namespace hbrb::server
