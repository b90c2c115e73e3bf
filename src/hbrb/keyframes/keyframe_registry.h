// The named keyframe databases of a server: each tied to the vocabulary it
// was made with, all bounded together (databases, and words held over all of
// them), each behind its own reader-writer lock.
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <shared_mutex>
#include <string>
#include <unordered_set>
#include <vector>

#include "hbrb/keyframes/keyframe_database.h"

namespace hbrb::keyframes {

struct KeyFrameRegistryLimits {
  std::size_t max_databases = 64;                         // Databases held at once.
  std::size_t max_total_postings = std::size_t{1} << 26;  // Words held over all databases.
  KeyFrameDatabaseLimits database;                        // Limits of each database.
  // Throws Error (kInvalidArgument) naming a limit that is 0.
  void Check() const;
};

// Words held over all databases of a registry, against its limit.
struct PostingsBudget {
  std::mutex mutex;
  std::size_t used = 0;
  std::size_t max = 0;
};

// One database with its vocabulary and lock. Use the methods, which lock.
class HeldKeyFrameDatabase {
 public:
  HeldKeyFrameDatabase(std::string name, std::uint32_t vocabulary_checksum, ScoringType scoring,
                       const KeyFrameDatabaseLimits& limits,
                       std::shared_ptr<PostingsBudget> budget);
  // Returns its words to the budget.
  ~HeldKeyFrameDatabase();
  HeldKeyFrameDatabase(const HeldKeyFrameDatabase&) = delete;
  HeldKeyFrameDatabase& operator=(const HeldKeyFrameDatabase&) = delete;

  const std::string& name() const { return name_; }
  std::uint32_t vocabulary_checksum() const { return vocabulary_checksum_; }
  std::size_t size() const;
  std::size_t postings() const;

  // KeyFrameDatabase::Add, also bounded by the registry's total (kResourceExhausted).
  void Add(KeyFrameId id, BowVector bow);
  void Erase(KeyFrameId id);
  void Clear();
  SharingKeyFrames FindSharing(const BowVector& query,
                               const std::unordered_set<KeyFrameId>& excluded) const;
  // Loop query, then Add unless `query_only`, under one lock, so that no other
  // keyframe comes between. `connected` receives the scores of the query with
  // the connected keyframes held (in the order given), as ORB-SLAM's
  // LoopClosing takes its minScore from them.
  SharingKeyFrames QueryThenAdd(KeyFrameId id, BowVector bow,
                                const std::vector<KeyFrameId>& connected, bool query_only,
                                std::vector<std::pair<KeyFrameId, float>>* connected_scores);

 private:
  void AddLocked(KeyFrameId id, BowVector bow);

  const std::string name_;
  const std::uint32_t vocabulary_checksum_;
  mutable std::shared_mutex mutex_;
  KeyFrameDatabase database_;
  std::shared_ptr<PostingsBudget> budget_;
};

class KeyFrameRegistry {
 public:
  explicit KeyFrameRegistry(KeyFrameRegistryLimits limits = {});

  // Throws Error: kAlreadyExists for a name held, kResourceExhausted beyond
  // max_databases. The name is the caller's to validate.
  std::shared_ptr<HeldKeyFrameDatabase> Create(const std::string& name,
                                               std::uint32_t vocabulary_checksum,
                                               ScoringType scoring);
  // Throws Error (kNotFound) for an unknown name.
  void Drop(const std::string& name);
  std::shared_ptr<HeldKeyFrameDatabase> Get(const std::string& name) const;
  // Sorted by name.
  std::vector<std::shared_ptr<HeldKeyFrameDatabase>> List() const;
  std::size_t total_postings() const;
  const KeyFrameRegistryLimits& limits() const { return limits_; }

 private:
  const KeyFrameRegistryLimits limits_;
  mutable std::mutex mutex_;
  std::map<std::string, std::shared_ptr<HeldKeyFrameDatabase>> databases_;
  // Shared with the databases, which a running call may hold after a Drop.
  std::shared_ptr<PostingsBudget> budget_;
};

}  // namespace hbrb::keyframes
