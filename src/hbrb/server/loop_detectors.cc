#include "hbrb/server/loop_detectors.h"

#include <utility>

namespace hbrb::server {

bool SameLoopOptions(const LoopDetectorOptions& a, const LoopDetectorOptions& b) {
  const GeometryOptions& ga = a.geometry;
  const GeometryOptions& gb = b.geometry;
  return a.recent_exclusion == b.recent_exclusion && a.max_results == b.max_results &&
         a.min_score == b.min_score && a.normalize_scores == b.normalize_scores &&
         a.min_prior_score == b.min_prior_score &&
         a.min_normalized_score == b.min_normalized_score && a.island_gap == b.island_gap &&
         a.min_island_size == b.min_island_size &&
         a.temporal_consistency == b.temporal_consistency &&
         a.max_island_distance == b.max_island_distance && a.max_query_gap == b.max_query_gap &&
         a.verify_geometry == b.verify_geometry && ga.levelsup == gb.levelsup &&
         ga.max_hamming == gb.max_hamming && ga.ratio == gb.ratio &&
         ga.check_orientation == gb.check_orientation &&
         ga.orientation_bins == gb.orientation_bins && ga.min_inliers == gb.min_inliers &&
         ga.min_inlier_ratio == gb.min_inlier_ratio && ga.ransac_threshold == gb.ransac_threshold &&
         ga.ransac_confidence == gb.ransac_confidence &&
         ga.ransac_max_iterations == gb.ransac_max_iterations;
}

std::shared_ptr<LoopDetector> LoopDetectors::Get(const std::string& name,
                                                 const std::shared_ptr<Database>& database,
                                                 const VocabularyPtr& vocabulary,
                                                 const LoopDetectorOptions& options) {
  std::lock_guard lock(mutex_);
  auto found = detectors_.find(name);
  if (found != detectors_.end()) {
    const Slot& slot = found->second;
    if (slot.detector->database() == database && slot.vocabulary == vocabulary &&
        SameLoopOptions(slot.detector->options(), options)) {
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
