// The server's loop detectors: one per place database, kept between calls.
#pragma once

#include <map>
#include <memory>
#include <mutex>
#include <string>

#include "hbrb/core/vocabulary.h"
#include "hbrb/loops/loop_detector.h"
#include "hbrb/place/database.h"

namespace hbrb::server {

// Thread-safe. The map is locked only to find or replace a detector; Detect
// itself serialises per database inside LoopDetector, so detection on
// different databases runs concurrently.
class LoopDetectors {
 public:
  // The detector of database `name`, made anew (a new sequence) when there is
  // none, when `database` is not the object the detector works on (the
  // database was dropped and recreated), when `vocabulary` is not its
  // vocabulary (a swap), or when `options` differ from its options. Throws
  // Error (kInvalidArgument) naming the field for invalid options.
  std::shared_ptr<LoopDetector> Get(const std::string& name,
                                    const std::shared_ptr<Database>& database,
                                    const VocabularyPtr& vocabulary,
                                    const LoopDetectorOptions& options);
  // Drops the detector of `name`, if any (its database was dropped).
  void Forget(const std::string& name);
  std::size_t size() const;

 private:
  struct Slot {
    std::shared_ptr<LoopDetector> detector;
    VocabularyPtr vocabulary;  // The vocabulary it was made with.
  };

  mutable std::mutex mutex_;
  std::map<std::string, Slot> detectors_;
};

}  // namespace hbrb::server
