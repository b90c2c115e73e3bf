#include "hbrb/keyframes/keyframe_registry.h"

#include <string>
#include <utility>

#include "hbrb/core/scoring.h"
#include "hbrb/util/error.h"

namespace hbrb::keyframes {

void KeyFrameRegistryLimits::Check() const {
  if (max_databases == 0) {
    throw Error(ErrorCode::kInvalidArgument,
                "keyframe registry limit max_databases must be at least 1");
  }
  if (max_total_postings == 0) {
    throw Error(ErrorCode::kInvalidArgument,
                "keyframe registry limit max_total_postings must be at least 1");
  }
  database.Check();
}

HeldKeyFrameDatabase::HeldKeyFrameDatabase(std::string name, std::uint32_t vocabulary_checksum,
                                           ScoringType scoring,
                                           const KeyFrameDatabaseLimits& limits,
                                           std::shared_ptr<PostingsBudget> budget)
    : name_(std::move(name)),
      vocabulary_checksum_(vocabulary_checksum),
      database_(scoring, limits),
      budget_(std::move(budget)) {}

HeldKeyFrameDatabase::~HeldKeyFrameDatabase() {
  std::lock_guard lock(budget_->mutex);
  budget_->used -= database_.postings();
}

std::size_t HeldKeyFrameDatabase::size() const {
  std::shared_lock lock(mutex_);
  return database_.size();
}

std::size_t HeldKeyFrameDatabase::postings() const {
  std::shared_lock lock(mutex_);
  return database_.postings();
}

void HeldKeyFrameDatabase::AddLocked(KeyFrameId id, BowVector bow) {
  const std::size_t words = bow.size();
  {
    std::lock_guard lock(budget_->mutex);
    if (words > budget_->max - budget_->used) {
      throw Error(ErrorCode::kResourceExhausted,
                  "keyframe " + std::to_string(id) + ": its " + std::to_string(words) +
                      " words would pass the server's limit of " + std::to_string(budget_->max) +
                      " words held over all keyframe databases");
    }
    budget_->used += words;
  }
  try {
    database_.Add(id, std::move(bow));
  } catch (...) {
    std::lock_guard lock(budget_->mutex);
    budget_->used -= words;
    throw;
  }
}

void HeldKeyFrameDatabase::Add(KeyFrameId id, BowVector bow) {
  std::unique_lock lock(mutex_);
  AddLocked(id, std::move(bow));
}

void HeldKeyFrameDatabase::Erase(KeyFrameId id) {
  std::unique_lock lock(mutex_);
  const std::size_t before = database_.postings();
  database_.Erase(id);
  std::lock_guard budget_lock(budget_->mutex);
  budget_->used -= before - database_.postings();
}

void HeldKeyFrameDatabase::Clear() {
  std::unique_lock lock(mutex_);
  const std::size_t before = database_.postings();
  database_.Clear();
  std::lock_guard budget_lock(budget_->mutex);
  budget_->used -= before;
}

SharingKeyFrames HeldKeyFrameDatabase::FindSharing(
    const BowVector& query, const std::unordered_set<KeyFrameId>& excluded) const {
  std::shared_lock lock(mutex_);
  return database_.FindSharing(query, excluded);
}

SharingKeyFrames HeldKeyFrameDatabase::QueryThenAdd(
    KeyFrameId id, BowVector bow, const std::vector<KeyFrameId>& connected, bool query_only,
    std::vector<std::pair<KeyFrameId, float>>* connected_scores) {
  if (connected.size() > database_.limits().max_excluded) {
    throw Error(ErrorCode::kResourceExhausted, std::to_string(connected.size()) +
                                                   " connected keyframes, more than the limit of " +
                                                   std::to_string(database_.limits().max_excluded));
  }
  std::unordered_set<KeyFrameId> excluded(connected.begin(), connected.end());
  excluded.insert(id);
  std::unique_lock lock(mutex_);
  if (!query_only && database_.Find(id) != nullptr) {
    throw Error(ErrorCode::kAlreadyExists, "keyframe " + std::to_string(id) + " is already held");
  }
  SharingKeyFrames sharing = database_.FindSharing(bow, excluded);
  connected_scores->clear();
  for (KeyFrameId other : connected) {
    if (const BowVector* held = database_.Find(other)) {
      connected_scores->emplace_back(other,
                                     static_cast<float>(Score(bow, *held, database_.scoring())));
    }
  }
  if (!query_only) AddLocked(id, std::move(bow));
  return sharing;
}

KeyFrameRegistry::KeyFrameRegistry(KeyFrameRegistryLimits limits)
    : limits_(limits), budget_(std::make_shared<PostingsBudget>()) {
  limits_.Check();
  budget_->max = limits_.max_total_postings;
}

std::shared_ptr<HeldKeyFrameDatabase> KeyFrameRegistry::Create(const std::string& name,
                                                               std::uint32_t vocabulary_checksum,
                                                               ScoringType scoring) {
  std::lock_guard lock(mutex_);
  if (databases_.count(name) != 0) {
    throw Error(ErrorCode::kAlreadyExists, "keyframe database '" + name + "' exists");
  }
  if (databases_.size() >= limits_.max_databases) {
    throw Error(ErrorCode::kResourceExhausted, "the server holds its limit of " +
                                                   std::to_string(limits_.max_databases) +
                                                   " keyframe databases; drop one first");
  }
  auto database = std::make_shared<HeldKeyFrameDatabase>(name, vocabulary_checksum, scoring,
                                                         limits_.database, budget_);
  databases_.emplace(name, database);
  return database;
}

void KeyFrameRegistry::Drop(const std::string& name) {
  std::shared_ptr<HeldKeyFrameDatabase> dropped;  // Destroyed outside the lock.
  std::lock_guard lock(mutex_);
  auto it = databases_.find(name);
  if (it == databases_.end()) {
    throw Error(ErrorCode::kNotFound, "no keyframe database '" + name + "'");
  }
  dropped = std::move(it->second);
  databases_.erase(it);
}

std::shared_ptr<HeldKeyFrameDatabase> KeyFrameRegistry::Get(const std::string& name) const {
  std::lock_guard lock(mutex_);
  auto it = databases_.find(name);
  if (it == databases_.end()) {
    throw Error(ErrorCode::kNotFound, "no keyframe database '" + name + "'");
  }
  return it->second;
}

std::vector<std::shared_ptr<HeldKeyFrameDatabase>> KeyFrameRegistry::List() const {
  std::lock_guard lock(mutex_);
  std::vector<std::shared_ptr<HeldKeyFrameDatabase>> list;
  for (const auto& [name, database] : databases_) list.push_back(database);
  return list;
}

std::size_t KeyFrameRegistry::total_postings() const {
  std::lock_guard lock(budget_->mutex);
  return budget_->used;
}

}  // namespace hbrb::keyframes
