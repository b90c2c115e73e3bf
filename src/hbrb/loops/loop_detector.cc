#include "hbrb/loops/loop_detector.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <string>

#include "hbrb/core/scoring.h"
#include "hbrb/util/bytes.h"
#include "hbrb/util/error.h"
#include "hbrb/util/limits.h"

namespace hbrb {
namespace {

void Require(bool condition, const std::string& field, const std::string& rule) {
  if (!condition) {
    throw Error(ErrorCode::kInvalidArgument, "LoopDetectorOptions." + field + " must be " + rule);
  }
}

// Keeps the matches whose angle difference falls in the three most populated
// bins (the second and third only with at least a tenth of the first's count).
void KeepDominantOrientations(const IndexedFrame& query, const IndexedFrame& match, int bins,
                              std::vector<FeatureMatch>* matches) {
  std::vector<int> bin_of(matches->size());
  std::vector<std::size_t> counts(static_cast<std::size_t>(bins), 0);
  for (std::size_t i = 0; i < matches->size(); ++i) {
    const FeatureMatch& m = (*matches)[i];
    double difference = query.frame.keypoints[m.query].angle - match.frame.keypoints[m.match].angle;
    difference = std::fmod(difference, 360.0);
    if (difference < 0) difference += 360.0;
    int bin = static_cast<int>(std::lround(difference * bins / 360.0)) % bins;
    bin_of[i] = bin;
    ++counts[static_cast<std::size_t>(bin)];
  }
  std::vector<int> order(static_cast<std::size_t>(bins));
  for (int b = 0; b < bins; ++b) order[static_cast<std::size_t>(b)] = b;
  std::stable_sort(order.begin(), order.end(), [&counts](int a, int b) {
    return counts[static_cast<std::size_t>(a)] > counts[static_cast<std::size_t>(b)];
  });
  std::vector<bool> keep(static_cast<std::size_t>(bins), false);
  const std::size_t top = counts[static_cast<std::size_t>(order[0])];
  for (int rank = 0; rank < std::min(3, bins); ++rank) {
    const std::size_t count =
        counts[static_cast<std::size_t>(order[static_cast<std::size_t>(rank)])];
    if (count == 0 || (rank > 0 && 10 * count < top)) break;
    keep[static_cast<std::size_t>(order[static_cast<std::size_t>(rank)])] = true;
  }
  std::size_t kept = 0;
  for (std::size_t i = 0; i < matches->size(); ++i) {
    if (keep[static_cast<std::size_t>(bin_of[i])]) (*matches)[kept++] = (*matches)[i];
  }
  matches->resize(kept);
}

void ValidateFrame(const Frame& frame, bool need_keypoints) {
  if (frame.descriptors.size() % kDescriptorBytes != 0) {
    throw Error(ErrorCode::kInvalidArgument,
                "Frame.descriptors: " + std::to_string(frame.descriptors.size()) +
                    " bytes is not a whole number of 32-byte descriptors");
  }
  const std::size_t n = frame.descriptors.size() / kDescriptorBytes;
  if ((need_keypoints || !frame.keypoints.empty()) && frame.keypoints.size() != n) {
    throw Error(ErrorCode::kInvalidArgument,
                "Frame.keypoints: " + std::to_string(frame.keypoints.size()) + " keypoints for " +
                    std::to_string(n) + " descriptors");
  }
}

void ThrowIfStopped(const StopCheck& stop) {
  if (stop && stop()) {
    throw Error(ErrorCode::kCancelled,
                "loop detection stopped: the call was cancelled or its deadline passed");
  }
}

// RANSAC work (iterations x points) of one round between stop checks.
constexpr std::size_t kRansacRoundWork = std::size_t{1} << 21;
// Matching work (descriptor comparisons) between stop checks.
constexpr std::size_t kMatchCheckWork = std::size_t{1} << 20;

}  // namespace

void GeometryOptions::Check() const {
  Require(levelsup >= 0 && levelsup <= kMaxDepth, "geometry.levelsup",
          "in [0, " + std::to_string(kMaxDepth) + "]");
  Require(max_hamming >= 0 && max_hamming <= 256, "geometry.max_hamming", "in [0, 256]");
  Require(ratio > 0 && ratio <= 1, "geometry.ratio", "in (0, 1]");
  Require(orientation_bins >= 1 && orientation_bins <= kMaxOrientationBins,
          "geometry.orientation_bins", "in [1, " + std::to_string(kMaxOrientationBins) + "]");
  Require(min_inliers >= 1, "geometry.min_inliers", ">= 1");
  Require(min_inlier_ratio >= 0 && min_inlier_ratio <= 1, "geometry.min_inlier_ratio", "in [0, 1]");
  Require(ransac_threshold > 0 && std::isfinite(ransac_threshold), "geometry.ransac_threshold",
          "finite and > 0");
  Require(ransac_confidence > 0 && ransac_confidence < 1, "geometry.ransac_confidence",
          "in (0, 1)");
  Require(ransac_max_iterations >= 1 && ransac_max_iterations <= kMaxRansacIterations,
          "geometry.ransac_max_iterations", "in [1, " + std::to_string(kMaxRansacIterations) + "]");
}

void LoopDetectorOptions::Check() const {
  Require(max_results >= 1 && max_results <= kMaxLoopResults, "max_results",
          "in [1, " + std::to_string(kMaxLoopResults) + "]");
  Require(std::isfinite(min_score), "min_score", "finite");
  Require(min_prior_score >= 0 && std::isfinite(min_prior_score), "min_prior_score",
          "finite and >= 0");
  Require(std::isfinite(min_normalized_score), "min_normalized_score", "finite");
  Require(island_gap >= 1, "island_gap", ">= 1");
  Require(min_island_size >= 1, "min_island_size", ">= 1");
  Require(temporal_consistency >= 1, "temporal_consistency", ">= 1");
  geometry.Check();
}

const char* LoopStatusName(LoopStatus status) {
  switch (status) {
    case LoopStatus::kLoop:
      return "loop";
    case LoopStatus::kTooEarly:
      return "too_early";
    case LoopStatus::kNoCandidate:
      return "no_candidate";
    case LoopStatus::kNotConsistent:
      return "not_consistent";
    case LoopStatus::kFailedGeometry:
      return "failed_geometry";
  }
  return "unknown";
}

std::vector<Island> ComputeIslands(std::vector<std::pair<EntryId, double>> results, EntryId gap,
                                   std::size_t min_size) {
  std::sort(results.begin(), results.end());
  std::vector<Island> islands;
  for (std::size_t i = 0; i < results.size(); ++i) {
    const auto [id, score] = results[i];
    if (i == 0 || id - results[i - 1].first >= gap) {
      islands.push_back(Island{id, id, id, score, 0, 0});
    }
    Island& island = islands.back();
    island.last = id;
    island.score += score;
    ++island.size;
    if (score > island.best_score) {
      island.best = id;
      island.best_score = score;
    }
  }
  std::erase_if(islands, [min_size](const Island& island) { return island.size < min_size; });
  std::stable_sort(islands.begin(), islands.end(),
                   [](const Island& a, const Island& b) { return a.score > b.score; });
  return islands;
}

TemporalConsistency::TemporalConsistency(EntryId max_query_gap, EntryId max_island_distance)
    : max_query_gap_(max_query_gap), max_island_distance_(max_island_distance) {}

int TemporalConsistency::Update(EntryId query_id, EntryId first, EntryId last) {
  bool consistent =
      count_ > 0 && query_id >= last_query_ && query_id - last_query_ <= max_query_gap_;
  if (consistent) {
    EntryId distance = 0;
    if (first > last_last_) {
      distance = first - last_last_;
    } else if (last_first_ > last) {
      distance = last_first_ - last;
    }
    consistent = distance <= max_island_distance_;
  }
  count_ = consistent ? count_ + 1 : 1;
  last_query_ = query_id;
  last_first_ = first;
  last_last_ = last;
  return count_;
}

void TemporalConsistency::Reset() { count_ = 0; }

std::vector<FeatureMatch> MatchFeatures(const IndexedFrame& query, const IndexedFrame& match,
                                        const GeometryOptions& options, const StopCheck& stop) {
  std::vector<FeatureMatch> matches;
  std::size_t work = 0;
  const std::uint8_t* query_descriptors = query.frame.descriptors.data();
  const std::uint8_t* match_descriptors = match.frame.descriptors.data();
  // Per matched-frame feature: index into `matches` of the match holding it.
  std::unordered_map<std::uint32_t, std::size_t> holder;
  auto q = query.features.begin();
  auto m = match.features.begin();
  while (q != query.features.end() && m != match.features.end()) {
    if (q->node < m->node) {
      ++q;
      continue;
    }
    if (m->node < q->node) {
      ++m;
      continue;
    }
    for (std::uint32_t qi : q->features) {
      work += m->features.size();
      if (work >= kMatchCheckWork) {
        work = 0;
        ThrowIfStopped(stop);
      }
      int best = std::numeric_limits<int>::max();
      int second = std::numeric_limits<int>::max();
      std::uint32_t best_index = 0;
      for (std::uint32_t mi : m->features) {
        const int distance = HammingDistance(query_descriptors + qi * kDescriptorBytes,
                                             match_descriptors + mi * kDescriptorBytes);
        if (distance < best) {
          second = best;
          best = distance;
          best_index = mi;
        } else if (distance < second) {
          second = distance;
        }
      }
      if (best > options.max_hamming) continue;
      if (second != std::numeric_limits<int>::max() &&
          static_cast<double>(best) >= options.ratio * second) {
        continue;
      }
      auto [slot, inserted] = holder.try_emplace(best_index, matches.size());
      if (inserted) {
        matches.push_back(FeatureMatch{qi, best_index, best});
      } else if (best < matches[slot->second].distance) {
        matches[slot->second] = FeatureMatch{qi, best_index, best};
      }
    }
    ++q;
    ++m;
  }
  if (options.check_orientation && !matches.empty()) {
    KeepDominantOrientations(query, match, options.orientation_bins, &matches);
  }
  return matches;
}

GeometryResult VerifyGeometry(const IndexedFrame& query, const IndexedFrame& match,
                              const GeometryOptions& options, const StopCheck& stop) {
  GeometryResult result;
  const std::vector<FeatureMatch> matches = MatchFeatures(query, match, options, stop);
  ThrowIfStopped(stop);
  result.matches = matches.size();
  // Eight points is the least RANSAC over fundamental matrices accepts.
  if (matches.size() < std::max<std::size_t>(options.min_inliers, 8)) return result;
  std::vector<cv::Point2f> query_points;
  std::vector<cv::Point2f> match_points;
  query_points.reserve(matches.size());
  match_points.reserve(matches.size());
  for (const FeatureMatch& m : matches) {
    const Keypoint& a = query.frame.keypoints[m.query];
    const Keypoint& b = match.frame.keypoints[m.match];
    query_points.emplace_back(a.x, a.y);
    match_points.emplace_back(b.x, b.y);
  }
  std::vector<std::uint8_t> mask;
  cv::Mat fundamental;
  const std::size_t n = matches.size();
  const std::size_t max_iterations = static_cast<std::size_t>(options.ransac_max_iterations);
  const std::size_t round_iterations = std::max<std::size_t>(1, kRansacRoundWork / n);
  if (round_iterations >= max_iterations) {
    // Small enough for one uninterrupted run (the common case).
    fundamental =
        cv::findFundamentalMat(query_points, match_points, cv::FM_RANSAC, options.ransac_threshold,
                               options.ransac_confidence, options.ransac_max_iterations, mask);
  } else {
    // Rounds of bounded work. OpenCV seeds its sampler alike on every call,
    // so each round sees the matches in another (deterministic) order.
    std::vector<std::size_t> order(n);
    std::vector<cv::Point2f> round_query(n);
    std::vector<cv::Point2f> round_match(n);
    std::size_t best_inliers = 0;
    std::size_t done = 0;
    std::uint64_t state = 0x9E3779B97F4A7C15ull;
    for (std::size_t round = 0; done < max_iterations; ++round) {
      ThrowIfStopped(stop);
      for (std::size_t i = 0; i < n; ++i) order[i] = i;
      if (round > 0) {
        for (std::size_t i = n - 1; i > 0; --i) {  // Fisher-Yates, splitmix64.
          state += 0x9E3779B97F4A7C15ull;
          std::uint64_t z = state;
          z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
          z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
          z ^= z >> 31;
          std::swap(order[i], order[static_cast<std::size_t>(z % (i + 1))]);
        }
      }
      for (std::size_t i = 0; i < n; ++i) {
        round_query[i] = query_points[order[i]];
        round_match[i] = match_points[order[i]];
      }
      const std::size_t iterations = std::min(round_iterations, max_iterations - done);
      std::vector<std::uint8_t> round_mask;
      const cv::Mat candidate = cv::findFundamentalMat(
          round_query, round_match, cv::FM_RANSAC, options.ransac_threshold,
          options.ransac_confidence, static_cast<int>(iterations), round_mask);
      done += iterations;
      if (candidate.rows == 3 && candidate.cols == 3 && round_mask.size() == n) {
        const std::size_t inliers =
            static_cast<std::size_t>(std::count(round_mask.begin(), round_mask.end(), 1));
        if (inliers > best_inliers) {
          best_inliers = inliers;
          fundamental = candidate.clone();
          mask.assign(n, 0);
          for (std::size_t i = 0; i < n; ++i) mask[order[i]] = round_mask[i];
        }
      }
      // Iterations the confidence needs at the best inlier share (7-point samples).
      const double w = static_cast<double>(best_inliers) / static_cast<double>(n);
      const double all_inliers = std::pow(w, 7.0);
      if (all_inliers >= 1.0) break;
      if (all_inliers > 0) {
        const double needed =
            std::log(1.0 - options.ransac_confidence) / std::log(1.0 - all_inliers);
        if (static_cast<double>(done) >= needed) break;
      }
    }
  }
  if (fundamental.rows != 3 || fundamental.cols != 3) return result;
  result.inliers = static_cast<std::size_t>(std::count(mask.begin(), mask.end(), 1));
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) {
      result.fundamental[static_cast<std::size_t>(3 * r + c)] = fundamental.at<double>(r, c);
    }
  }
  result.verified = result.inliers >= options.min_inliers &&
                    static_cast<double>(result.inliers) >=
                        options.min_inlier_ratio * static_cast<double>(result.matches);
  return result;
}

namespace {

constexpr char kGeometryMagic[4] = {'H', 'B', 'G', '1'};
// Magic, u32 count, u32 flags (bit 0: has a time stamp), u32 zero, f64 time stamp.
constexpr std::size_t kGeometryHeaderBytes = 24;
constexpr std::size_t kGeometryKeypointBytes = 16;  // f32 x, y, angle; i32 octave.

}  // namespace

std::string EncodeFrameGeometry(const Frame& frame) {
  const std::size_t count = frame.keypoints.size();
  ByteWriter out(kGeometryHeaderBytes + count * kGeometryKeypointBytes + frame.descriptors.size());
  out.Bytes(kGeometryMagic, 4);
  out.U32(static_cast<std::uint32_t>(count));
  out.U32(frame.timestamp.has_value() ? 1 : 0);
  out.U32(0);
  out.F64(frame.timestamp.value_or(0));
  for (const Keypoint& keypoint : frame.keypoints) {
    out.F32(keypoint.x);
    out.F32(keypoint.y);
    out.F32(keypoint.angle);
    out.I32(keypoint.octave);
  }
  out.Bytes(frame.descriptors.data(), frame.descriptors.size());
  return std::string(AsStringView(out.bytes()));
}

Frame DecodeFrameGeometry(std::string_view bytes, const std::string& source) {
  if (bytes.size() < kGeometryHeaderBytes || std::memcmp(bytes.data(), kGeometryMagic, 4) != 0) {
    throw Error(ErrorCode::kCorrupt, source + ": not frame geometry (wrong magic or truncated)");
  }
  ByteReader in(bytes, source);
  in.Skip(4, "magic");
  const std::uint32_t count = in.U32("keypoint count");
  const std::uint64_t expected =
      kGeometryHeaderBytes + std::uint64_t{count} * (kGeometryKeypointBytes + kDescriptorBytes);
  if (bytes.size() != expected) {
    throw Error(ErrorCode::kCorrupt, source + ": " + std::to_string(bytes.size()) +
                                         " bytes of frame geometry for " + std::to_string(count) +
                                         " keypoints (expected " + std::to_string(expected) + ")");
  }
  Frame frame;
  const std::uint32_t flags = in.U32("flags");
  in.Skip(4, "reserved");
  const double timestamp = in.F64("time stamp");
  if (flags & 1u) frame.timestamp = timestamp;
  frame.keypoints.resize(count);
  for (Keypoint& keypoint : frame.keypoints) {
    keypoint.x = in.F32("keypoint x");
    keypoint.y = in.F32("keypoint y");
    keypoint.angle = in.F32("keypoint angle");
    keypoint.octave = in.I32("keypoint octave");
  }
  const std::uint8_t* descriptors = in.Bytes(std::size_t{count} * kDescriptorBytes, "descriptors");
  frame.descriptors.assign(descriptors, descriptors + std::size_t{count} * kDescriptorBytes);
  return frame;
}

LoopDetector::LoopDetector(VocabularyPtr vocabulary, const LoopDetectorOptions& options,
                           std::shared_ptr<PlaceStore> database)
    : vocabulary_(std::move(vocabulary)),
      options_(options),
      database_(database ? std::move(database)
                         : std::make_shared<PlaceStore>(
                               vocabulary_ ? vocabulary_->checksum() : 0,
                               vocabulary_ ? vocabulary_->scoring() : ScoringType::kL1)),
      consistency_(options.max_query_gap, options.max_island_distance) {
  if (!vocabulary_) throw Error(ErrorCode::kInvalidArgument, "LoopDetector: no vocabulary");
  options_.Check();
  if (vocabulary_->scoring() == ScoringType::kKL) {
    throw Error(ErrorCode::kInvalidArgument,
                "LoopDetector: scoring kl is a divergence; loop detection needs a similarity");
  }
  if (database_->vocabulary_checksum() != vocabulary_->checksum() ||
      database_->scoring() != vocabulary_->scoring()) {
    throw Error(ErrorCode::kInvalidArgument,
                "LoopDetector: the database belongs to another vocabulary (checksum " +
                    std::to_string(database_->vocabulary_checksum()) + ", vocabulary " +
                    std::to_string(vocabulary_->checksum()) + ")");
  }
}

IndexedFrame LoopDetector::Index(const Frame& frame, BowVector* bow) const {
  IndexedFrame indexed;
  indexed.frame = frame;
  vocabulary_->Transform(frame.descriptors.data(), frame.descriptors.size() / kDescriptorBytes, bow,
                         &indexed.features, options_.geometry.levelsup);
  return indexed;
}

const LoopDetector::StoredFrame* LoopDetector::FindGeometryLocked(EntryId id,
                                                                  StoredFrame* scratch) const {
  const auto attached = frames_.find(id);
  if (attached != frames_.end()) return &attached->second;
  const std::optional<std::string> bytes = database_->Geometry(id);
  if (!bytes || bytes->empty()) return nullptr;
  try {
    const Frame frame = DecodeFrameGeometry(*bytes, "entry " + std::to_string(id) + " geometry");
    BowVector bow;
    scratch->indexed = Index(frame, &bow);
    scratch->timestamp = frame.timestamp;
  } catch (const Error&) {
    return nullptr;  // Not made by EncodeFrameGeometry: no usable geometry.
  }
  return scratch;
}

LoopResult LoopDetector::Detect(const Frame& frame, bool add, const StopCheck& stop) {
  return DetectWith(frame,
                    add ? AddFn([this](BowVector bow, EntryMetadata metadata, std::string geometry,
                                       const LoopResult&) {
                      return database_->Add(std::move(bow), std::move(metadata),
                                            std::move(geometry));
                    })
                        : AddFn(),
                    stop);
}

void LoopDetector::DetectDeferred(const Frame& frame, bool add, DetectCallback done,
                                  const StopCheck& stop) {
  if (!add) {
    done(DetectWith(frame, AddFn(), stop), nullptr);
    return;
  }
  DetectWith(
      frame,
      [this, &done](BowVector bow, EntryMetadata metadata, std::string geometry,
                    const LoopResult& so_far) {
        return database_->AddDeferred(std::move(bow), std::move(metadata), std::move(geometry),
                                      [result = so_far, done = std::move(done)](
                                          EntryId id, std::exception_ptr failure) mutable {
                                        result.query_id = id;
                                        result.added = true;
                                        done(result, failure);
                                      });
      },
      stop);
}

LoopResult LoopDetector::DetectWith(const Frame& frame, const AddFn& add_frame,
                                    const StopCheck& stop) {
  const bool add = static_cast<bool>(add_frame);
  ValidateFrame(frame, options_.verify_geometry);
  BowVector bow;
  IndexedFrame indexed = Index(frame, &bow);

  std::lock_guard lock(mutex_);
  ThrowIfStopped(stop);  // It may have waited for the lock past its deadline.
  LoopResult result;
  result.query_id = database_->next_id();
  if (previous_) result.prior_score = Score(bow, *previous_, vocabulary_->scoring());

  // A read-only call works on a copy of the sequence's state.
  TemporalConsistency scratch_consistency = add ? TemporalConsistency(0, 0) : consistency_;
  TemporalConsistency& consistency = add ? consistency_ : scratch_consistency;
  auto finish = [&](LoopStatus status) {
    result.status = status;
    if (add) previous_ = bow;
    if (add) {
      EntryMetadata metadata;
      metadata.timestamp = frame.timestamp.value_or(0);
      result.query_id =
          add_frame(bow, std::move(metadata),
                    frame.keypoints.empty() ? "" : EncodeFrameGeometry(frame), result);
      result.added = true;
    }
    return result;
  };

  if (result.query_id <= options_.recent_exclusion) return finish(LoopStatus::kTooEarly);
  DatabaseQueryOptions query;
  query.max_results = options_.max_results;
  query.max_id = result.query_id - options_.recent_exclusion;
  query.min_score = options_.min_score;
  const std::vector<DatabaseQueryResult> found = database_->Query(bow, query);
  if (found.empty()) return finish(LoopStatus::kNoCandidate);
  result.top_entry = found.front().entry;
  result.top_score = found.front().score;

  double divisor = 1;
  if (options_.normalize_scores) {
    if (!previous_ || result.prior_score < options_.min_prior_score) {
      return finish(LoopStatus::kNoCandidate);
    }
    divisor = result.prior_score;
  }
  std::vector<std::pair<EntryId, double>> candidates;
  for (const DatabaseQueryResult& r : found) {
    const double normalized = r.score / divisor;
    if (normalized >= options_.min_normalized_score) candidates.emplace_back(r.entry, normalized);
  }
  const std::vector<Island> islands =
      ComputeIslands(std::move(candidates), options_.island_gap, options_.min_island_size);
  if (islands.empty()) return finish(LoopStatus::kNoCandidate);

  const Island& best = islands.front();
  result.match = best.best;
  result.normalized_score = best.best_score;
  result.score = best.best_score * divisor;
  StoredFrame scratch;
  const StoredFrame* stored = FindGeometryLocked(best.best, &scratch);
  for (const DatabaseQueryResult& r : found) {
    if (r.entry != best.best) continue;
    result.score = r.score;
    result.match_timestamp = stored != nullptr ? stored->timestamp : r.metadata.timestamp;
  }
  result.island_first = best.first;
  result.island_last = best.last;
  result.island_score = best.score;
  result.consistent_queries = consistency.Update(result.query_id, best.first, best.last);
  if (result.consistent_queries < options_.temporal_consistency) {
    return finish(LoopStatus::kNotConsistent);
  }
  if (!options_.verify_geometry) return finish(LoopStatus::kLoop);
  if (stored == nullptr || stored->indexed.frame.keypoints.size() * kDescriptorBytes !=
                               stored->indexed.frame.descriptors.size()) {
    return finish(LoopStatus::kFailedGeometry);
  }
  const GeometryResult geometry = VerifyGeometry(indexed, stored->indexed, options_.geometry, stop);
  result.matches = geometry.matches;
  result.inliers = geometry.inliers;
  result.fundamental = geometry.fundamental;
  return finish(geometry.verified ? LoopStatus::kLoop : LoopStatus::kFailedGeometry);
}

void LoopDetector::AttachGeometry(EntryId id, const Frame& frame) {
  ValidateFrame(frame, options_.verify_geometry);
  if (!database_->Contains(id)) {
    throw Error(ErrorCode::kNotFound, "LoopDetector: no database entry " + std::to_string(id));
  }
  BowVector bow;
  IndexedFrame indexed = Index(frame, &bow);
  std::lock_guard lock(mutex_);
  frames_[id] = StoredFrame{std::move(indexed), frame.timestamp};
}

void LoopDetector::ResetSequence() {
  std::lock_guard lock(mutex_);
  previous_.reset();
  consistency_.Reset();
}

std::size_t LoopDetector::attached_frames() const {
  std::lock_guard lock(mutex_);
  return frames_.size();
}

}  // namespace hbrb
