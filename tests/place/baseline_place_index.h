// The place index as it was before its posting lists were compacted (see
// baseline_place_index.cc): the reference for the compact PlaceIndex in the
// tests and the benchmarks. Same queries, same locking.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <map>
#include <memory>
#include <shared_mutex>
#include <utility>
#include <vector>

#include "hbrb/core/types.h"
#include "hbrb/place/place_index.h"

namespace hbrb {

class BaselinePlaceIndex {
 public:
  explicit BaselinePlaceIndex(ScoringType scoring);
  BaselinePlaceIndex(const BaselinePlaceIndex&) = delete;
  BaselinePlaceIndex& operator=(const BaselinePlaceIndex&) = delete;

  ScoringType scoring() const { return scoring_; }
  // As PlaceIndex's.
  void Insert(EntryId id, PlaceEntryPtr entry);
  void InsertBatch(std::vector<std::pair<EntryId, PlaceEntryPtr>> entries);
  bool Erase(EntryId id);
  std::vector<DatabaseQueryResult> Query(const BowVector& query,
                                         const DatabaseQueryOptions& options = {}) const;
  std::size_t size() const;
  // Bytes held by the posting lists (capacity, not size) and their tables.
  std::size_t posting_bytes() const;

 private:
  struct __attribute__((packed)) Posting {
    std::uint32_t entry;
    double value;
  };
  static constexpr unsigned kChunkBits = 12;
  static constexpr std::size_t kWordsPerChunk = std::size_t{1} << kChunkBits;
  using PostingChunk = std::array<std::vector<Posting>, kWordsPerChunk>;

  void InsertLocked(EntryId id, const PlaceEntryPtr& entry);
  void InsertStagedLocked(const std::vector<std::pair<EntryId, PlaceEntryPtr>>& entries);
  std::vector<Posting>& Postings(WordId word);
  const std::vector<Posting>* FindPostings(WordId word) const;

  const ScoringType scoring_;
  mutable std::shared_mutex mutex_;
  std::map<EntryId, PlaceEntryPtr> entries_;
  EntryId next_id_ = 0;
  std::vector<std::unique_ptr<PostingChunk>> inverted_;
};

}  // namespace hbrb
