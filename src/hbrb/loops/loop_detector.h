// Loop detection over a place database: DLoopDetector-style candidate
// selection (recent-frame exclusion, score normalisation by the previous
// frame, islands, temporal consistency) followed by geometric verification
// (feature matching within FeatureVector nodes, fundamental matrix by RANSAC).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <exception>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <unordered_map>
#include <utility>
#include <vector>

#include "hbrb/core/types.h"
#include "hbrb/core/vocabulary.h"
#include "hbrb/features/features.h"
#include "hbrb/place/place_store.h"

namespace hbrb {

// One image as the detector sees it. Only x, y, angle and octave of the
// keypoints are used.
struct Frame {
  std::vector<std::uint8_t> descriptors;  // n x 32 packed bytes.
  std::vector<Keypoint> keypoints;        // One per descriptor (may be empty without geometry).
  std::optional<double> timestamp;        // Caller's time stamp, kept as entry metadata.
};

// Upper bounds of the options a client may set (they bound the memory and
// time of one query): result list, histogram and RANSAC work.
inline constexpr std::size_t kMaxLoopResults = 10000;
inline constexpr int kMaxOrientationBins = 360;
inline constexpr int kMaxRansacIterations = 10000;

struct GeometryOptions {
  int levelsup = 2;               // FeatureVector level: features match within these nodes.
  int max_hamming = 50;           // Largest Hamming distance of an accepted match.
  double ratio = 0.75;            // Best distance must be below ratio x the second best.
  bool check_orientation = true;  // Keep matches in the 3 dominant angle-difference bins.
  int orientation_bins = 30;      // Bins of the angle-difference histogram (360 / bins deg).
  std::size_t min_inliers = 12;   // RANSAC inliers needed to accept a loop.
  // Share of the putative matches that must be inliers: with hundreds of
  // matches, 12 chance inliers are likely; true revisits keep well over half.
  double min_inlier_ratio = 0.25;
  double ransac_threshold = 2.0;    // Largest epipolar distance of an inlier, pixels.
  double ransac_confidence = 0.99;  // RANSAC confidence.
  int ransac_max_iterations = 500;  // RANSAC iteration cap.

  // Throws Error (kInvalidArgument) naming the first field out of its range
  // (levelsup 0..kMaxDepth, bins 1..kMaxOrientationBins, iterations
  // 1..kMaxRansacIterations, ratios in their intervals).
  void Check() const;
  bool operator==(const GeometryOptions&) const = default;
};

// Defaults follow DLoopDetector (docs/algorithms.md section 5).
struct LoopDetectorOptions {
  // Entries whose id is within this distance of the query (query_id - id <=
  // recent_exclusion) are never candidates; a query before any entry is that
  // far back is answered kTooEarly.
  std::size_t recent_exclusion = 20;
  std::size_t max_results = 50;       // Database results considered per query.
  double min_score = 0;               // Raw scores below this are dropped.
  bool normalize_scores = true;       // Divide scores by the score against the previous frame.
  double min_prior_score = 0.005;     // Below this prior score, no normalisation: no candidate.
  double min_normalized_score = 0.3;  // Normalised scores below this are dropped (alpha).
  EntryId island_gap = 3;             // Results whose ids differ by less than this share an island.
  std::size_t min_island_size = 1;    // Islands with fewer results are dropped.
  int temporal_consistency = 3;       // Consecutive consistent queries needed (k; 1 disables).
  EntryId max_island_distance = 3;    // Islands of consecutive queries this close are consistent.
  EntryId max_query_gap = 2;          // Queries further apart than this break the consistency.
  bool verify_geometry = true;        // Run the geometric check (else accept consistent islands).
  GeometryOptions geometry;           // The geometric check.

  // Throws Error (kInvalidArgument) naming the first field out of its range
  // (max_results 1..kMaxLoopResults, finite thresholds, gaps and sizes >= 1),
  // then checks `geometry`. LoopDetector's constructor calls it.
  void Check() const;
  // Every field compared: a new field changes equality without further code.
  bool operator==(const LoopDetectorOptions&) const = default;
};

enum class LoopStatus {
  kLoop,            // A verified loop.
  kTooEarly,        // Not enough frames before the query outside the recent-frame exclusion.
  kNoCandidate,     // No database result survived the score thresholds (or the prior was too low).
  kNotConsistent,   // A candidate island, not yet consistent over enough queries.
  kFailedGeometry,  // Consistent, but the geometric check rejected it.
};

// "loop", "too_early", "no_candidate", "not_consistent", "failed_geometry".
const char* LoopStatusName(LoopStatus status);

struct LoopResult {
  LoopStatus status = LoopStatus::kNoCandidate;  // Outcome.
  EntryId query_id = 0;                          // Id the frame got (when added) or would have got.
  bool added = false;                            // The frame was added to the database.
  // Raw retrieval: the best database result outside the exclusion, if any.
  std::optional<EntryId> top_entry;  // Its id.
  double top_score = 0;              // Its raw score.
  double prior_score = 0;            // Score of the query against the previous frame (0 if none).
  // The best island (meaningful from kNotConsistent on).
  EntryId match = 0;            // Best entry of the island: the loop's matched entry.
  double score = 0;             // Raw score of `match`.
  double normalized_score = 0;  // Score of `match` divided by the prior (= score without it).
  EntryId island_first = 0;     // Lowest id of the island.
  EntryId island_last = 0;      // Highest id of the island.
  double island_score = 0;      // Summed (normalised) scores of the island.
  int consistent_queries = 0;   // Consecutive consistent queries, this one included.
  // Geometric check (meaningful for kLoop and kFailedGeometry).
  std::size_t matches = 0;  // Putative feature matches.
  std::size_t inliers = 0;  // RANSAC inliers.
  // Fundamental matrix, row-major: x_match^T F x_query = 0 in pixels; the
  // relative geometry estimate. Zero unless the check ran and found one.
  std::array<double, 9> fundamental{};
  std::optional<double> match_timestamp;  // Time stamp stored with `match`.

  bool detected() const { return status == LoopStatus::kLoop; }
};

// A group of database results with close ids.
struct Island {
  EntryId first = 0;      // Lowest id.
  EntryId last = 0;       // Highest id.
  EntryId best = 0;       // Id of the best-scoring member.
  double best_score = 0;  // Its score.
  double score = 0;       // Summed scores of the members.
  std::size_t size = 0;   // Members.
};

// Groups (id, score) pairs into islands: sorted by id, a result joins the
// previous one's island when its id is less than `gap` above it. Islands with
// fewer than `min_size` members are dropped; the rest come best summed score
// first (ties to the lower first id).
std::vector<Island> ComputeIslands(std::vector<std::pair<EntryId, double>> results, EntryId gap,
                                   std::size_t min_size);

// Temporal consistency of the best islands of successive queries.
class TemporalConsistency {
 public:
  TemporalConsistency(EntryId max_query_gap, EntryId max_island_distance);

  // Records the best island [first, last] of query `query_id` (increasing
  // between calls) and returns how many consecutive queries, this one
  // included, matched islands that overlap or lie within max_island_distance
  // of the previous query's island, with at most max_query_gap between queries.
  int Update(EntryId query_id, EntryId first, EntryId last);
  void Reset();
  int count() const { return count_; }

 private:
  EntryId max_query_gap_;
  EntryId max_island_distance_;
  int count_ = 0;
  EntryId last_query_ = 0;
  EntryId last_first_ = 0;
  EntryId last_last_ = 0;
};

// A frame with its FeatureVector, as stored for geometric checks.
struct IndexedFrame {
  Frame frame;             // Descriptors and keypoints.
  FeatureVector features;  // Feature indices grouped by node at GeometryOptions::levelsup.
};

// Polled during the long parts of a detection (feature matching, RANSAC):
// true stops it with Error (kCancelled). Empty: never stops. Lets a caller
// whose deadline passed or who was cancelled release the detector within a
// bounded time.
using StopCheck = std::function<bool()>;

struct FeatureMatch {
  std::uint32_t query = 0;  // Feature index in the query frame.
  std::uint32_t match = 0;  // Feature index in the matched frame.
  int distance = 0;         // Hamming distance.
};

// Matches features within shared FeatureVector nodes: the nearest neighbour
// within max_hamming passing the ratio test, one-to-one (the closer query
// wins a contested feature), then the orientation check if enabled.
std::vector<FeatureMatch> MatchFeatures(const IndexedFrame& query, const IndexedFrame& match,
                                        const GeometryOptions& options, const StopCheck& stop = {});

struct GeometryResult {
  bool verified = false;                // At least min_inliers inliers, and min_inlier_ratio.
  std::size_t matches = 0;              // Putative matches.
  std::size_t inliers = 0;              // RANSAC inliers (0 when RANSAC did not run).
  std::array<double, 9> fundamental{};  // As LoopResult::fundamental.
};

// MatchFeatures, then a fundamental matrix by RANSAC over the matches' keypoints.
// With many matches RANSAC runs in rounds of bounded work (each over the
// matches in a different order, the best model kept, stopping once the
// confidence is reached or ransac_max_iterations are done), `stop` polled
// between rounds; throws Error (kCancelled) when it returns true.
GeometryResult VerifyGeometry(const IndexedFrame& query, const IndexedFrame& match,
                              const GeometryOptions& options, const StopCheck& stop = {});

// The geometry bytes the detector stores with the entries it adds
// (PlaceStore::Add's `geometry`): keypoints (x, y, angle, octave), descriptors
// and whether the frame had a time stamp. Decode throws Error (kCorrupt)
// naming `source`.
std::string EncodeFrameGeometry(const Frame& frame);
Frame DecodeFrameGeometry(std::string_view bytes, const std::string& source);

// The detector. Detect serialises on an internal mutex (one writer; other
// readers of the database may run concurrently). Candidates come from
// PlaceStore::Query. The geometry of a frame added through Detect is stored in
// the database with its entry (so it is as durable as the entry); geometry
// given through AttachGeometry is kept by the detector and takes precedence.
// An entry without either (added to the database by others) fails the
// geometric check as a match.
class LoopDetector {
 public:
  // Uses `database` when given (it must belong to `vocabulary`: same checksum
  // and scoring, else Error kInvalidArgument), otherwise a new one. Throws
  // Error (kInvalidArgument) naming the field for invalid options, and for a
  // vocabulary scored by KL (a divergence, not a similarity).
  LoopDetector(VocabularyPtr vocabulary, const LoopDetectorOptions& options = {},
               std::shared_ptr<PlaceStore> database = nullptr);
  LoopDetector(const LoopDetector&) = delete;
  LoopDetector& operator=(const LoopDetector&) = delete;

  // Looks for a loop closing at `frame`, then adds it to the database (and
  // keeps its geometry) when `add`. Without `add` the call reads only: the
  // sequence (previous frame, temporal consistency) is used as it stands and
  // left unchanged, as if the call had not been made. Throws Error (kInvalidArgument) when the
  // descriptors are not whole, or keypoints do not match them while the
  // geometric check is on.
  // `stop` is polled once the detector's lock is held and during the
  // geometric check; when it returns true, Detect throws Error (kCancelled),
  // the lock is released and nothing is added.
  LoopResult Detect(const Frame& frame, bool add = true, const StopCheck& stop = {});
  // Gets the answer and, when the frame was added, the failure that kept it
  // from being durable (nullptr once it is).
  using DetectCallback = std::function<void(const LoopResult& result, std::exception_ptr failure)>;
  // Detect that does not wait for the added frame to be durable (see
  // PlaceStore::AddDeferred): `done` runs at once without `add`, else once the
  // frame is durable, on this thread or the database listener's. Throws as
  // Detect (then `done` is never called).
  void DetectDeferred(const Frame& frame, bool add, DetectCallback done,
                      const StopCheck& stop = {});

  // Keeps the geometry of an entry already in the database (e.g. one added
  // without it), in memory, in place of any it has. Throws Error (kNotFound)
  // when there is no such entry, (kInvalidArgument) as Detect.
  void AttachGeometry(EntryId id, const Frame& frame);

  // Forgets the previous frame and the temporal window (a new sequence).
  void ResetSequence();

  const LoopDetectorOptions& options() const { return options_; }
  const Vocabulary& vocabulary() const { return *vocabulary_; }
  const std::shared_ptr<PlaceStore>& database() const { return database_; }
  // Frames given through AttachGeometry.
  std::size_t attached_frames() const;

 private:
  struct StoredFrame {
    IndexedFrame indexed;
    std::optional<double> timestamp;
  };

  // Adds the frame's entry (given the answer so far) and returns its id; empty:
  // query only.
  using AddFn = std::function<EntryId(BowVector bow, EntryMetadata metadata, std::string geometry,
                                      const LoopResult& so_far)>;
  LoopResult DetectWith(const Frame& frame, const AddFn& add_frame, const StopCheck& stop);
  IndexedFrame Index(const Frame& frame, BowVector* bow) const;
  // The geometry of entry `id`: attached, else decoded from the database into
  // `scratch`; nullptr when there is none usable.
  const StoredFrame* FindGeometryLocked(EntryId id, StoredFrame* scratch) const;

  const VocabularyPtr vocabulary_;
  const LoopDetectorOptions options_;
  const std::shared_ptr<PlaceStore> database_;
  mutable std::mutex mutex_;
  std::unordered_map<EntryId, StoredFrame> frames_;
  std::optional<BowVector> previous_;
  TemporalConsistency consistency_;
};

}  // namespace hbrb
