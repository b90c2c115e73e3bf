#include "hbrb/server/loop_detectors.h"

#include <utility>

namespace hbrb::server {

std::shared_ptr<LoopDetector> LoopDetectors::Get(const std::string& name,
                                                 const std::shared_ptr<Database>& database,
                                                 const VocabularyPtr& vocabulary,
                                                 const LoopDetectorOptions& options) {
  std::lock_guard lock(mutex_);
  auto found = detectors_.find(name);
  if (found != detectors_.end()) {
    const Slot& slot = found->second;
    if (slot.detector->database() == database && slot.vocabulary == vocabulary &&
        slot.detector->options() == options) {
      return slot.detector;
    }
  }
  // Constructed before the old one is replaced: invalid options leave it be.
  auto detector = std::make_shared<LoopDetector>(vocabulary, options, database);
  detectors_[name] = Slot{detector, vocabulary};
  return detector;
}

void LoopDetectors::Forget(const std::string& name) {
  std::lock_guard lock(mutex_);
  detectors_.erase(name);
}

std::size_t LoopDetectors::size() const {
  std::lock_guard lock(mutex_);
  return detectors_.size();
}

}  // namespace hbrb::server
