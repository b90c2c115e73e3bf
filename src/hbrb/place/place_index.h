// The in-memory index of a place database: bag-of-words vectors of images
// indexed by word, answering "which earlier images look like this one"
// (DBoW2's Database semantics), and the snapshot format that stores it. The
// index knows nothing of ids being assigned, logs or durability: PlaceStore
// (place_store.h) owns the write path.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <shared_mutex>
#include <string>
#include <utility>
#include <vector>

#include "hbrb/core/types.h"
#include "hbrb/util/limits.h"

namespace hbrb {

using EntryId = std::uint64_t;

// Ids are 0 .. kMaxEntryId (the index keeps them in 32 bits).
inline constexpr EntryId kMaxEntryId = 0xFFFFFFFEu;

// Data kept with an entry for the caller, returned with query results.
struct EntryMetadata {
  double timestamp = 0;  // Caller's time stamp (e.g. seconds).
  std::string data;      // Opaque caller bytes.
};

struct DatabaseQueryOptions {
  std::size_t max_results = 10;   // Best results returned (0 returns none).
  std::optional<EntryId> max_id;  // Only entries with id < max_id (exclusive, as DBoW2).
  double min_score = 0;           // Results scoring below this are dropped.
};

struct DatabaseQueryResult {
  EntryId entry = 0;             // Entry id.
  double score = 0;              // hbrb::Score(query, entry vector, scoring).
  std::size_t common_words = 0;  // Words shared by the query and the entry.
  EntryMetadata metadata;        // The entry's metadata.
};

// One entry: immutable once indexed, shared by the index and a snapshot being
// written from it.
struct PlaceEntry {
  BowVector bow;  // Sorted by word, as Transform makes it.
  EntryMetadata metadata;
  std::string geometry;  // Opaque bytes (e.g. keypoints and descriptors), not in query results.
};
using PlaceEntryPtr = std::shared_ptr<const PlaceEntry>;

// Throws Error (kInvalidArgument) naming the entry at fault unless word ids
// are strictly increasing and below `words` (kMaxWords: the largest
// vocabulary) and every value is finite.
void ValidateBow(const BowVector& bow, std::uint32_t words = kMaxWords);

// A vocabulary's word count, for checking the word ids read from the files of
// a database made by it (whose vectors only hold ids below `words`).
struct VocabularyWords {
  std::uint32_t checksum = 0;       // The vocabulary (Vocabulary::checksum()).
  std::uint32_t words = kMaxWords;  // Its word count, 1..kMaxWords.
};

// The largest word id read from a database's files, and where it was read.
struct StoredWord {
  WordId id = 0;
  std::string where;  // "<file>: offset N".
};

// The word ids a database of vocabulary `checksum` may hold: below
// vocabulary->words when it is that vocabulary, else below kMaxWords.
std::uint32_t WordLimit(const std::optional<VocabularyWords>& vocabulary, std::uint32_t checksum);

// Thread-safe: any number of concurrent queries; inserts and erases take the
// lock exclusively. Each thread that has queried keeps 256 KiB of scratch
// space for its next queries (of any index). Every index belongs to one vocabulary (its checksum);
// callers must only pass vectors made by it.
class PlaceIndex {
 public:
  // `scoring` is the vocabulary's scoring type, used for every query.
  PlaceIndex(std::uint32_t vocabulary_checksum, ScoringType scoring);
  PlaceIndex(const PlaceIndex&) = delete;
  PlaceIndex& operator=(const PlaceIndex&) = delete;

  std::uint32_t vocabulary_checksum() const { return vocabulary_checksum_; }
  ScoringType scoring() const { return scoring_; }

  // Indexes `entry` (its vector validated by the caller) under `id`, which
  // must be at least next_id() (throws Error kInvalidArgument otherwise);
  // next_id() becomes id + 1.
  void Insert(EntryId id, PlaceEntryPtr entry);
  // Insert of many entries (ids increasing, the first at least next_id();
  // throws Error kInvalidArgument before indexing any otherwise), each
  // posting list grown once for all of them (start-up's bulk load). Should
  // an allocation fail midway, the index is to be discarded (as Open does).
  void InsertBatch(std::vector<std::pair<EntryId, PlaceEntryPtr>> entries);
  // Removes an entry; false when there is none.
  bool Erase(EntryId id);
  // Raises next_id() to `next_id` (a snapshot's ids end past its last entry).
  void AdvanceNextId(EntryId next_id);

  // Entries sharing at least one word with `query`, best first, ties by
  // increasing id. Best is the highest score, except for KL (a divergence)
  // where it is the lowest; min_score does not apply to KL. Exact: every
  // score is hbrb::Score(query, entry vector) bit for bit, computed from the
  // entry's own vector. The postings' 16-bit weights only bound each
  // entry's score (the sum of its terms within about 2^-12 of the one over
  // decoded weights, relative, for query values >= 0), so that only the
  // entries that may rank among the results are scored so.
  std::vector<DatabaseQueryResult> Query(const BowVector& query,
                                         const DatabaseQueryOptions& options = {}) const;
  // The entry `id`, or null.
  PlaceEntryPtr Find(EntryId id) const;
  // Up to `max_count` entries with from <= id < end, by increasing id.
  std::vector<std::pair<EntryId, PlaceEntryPtr>> Range(EntryId from, EntryId end,
                                                       std::size_t max_count) const;

  std::size_t size() const;
  EntryId next_id() const;
  bool Contains(EntryId id) const;
  // Bytes held by the posting lists: their allocations (capacity, not size),
  // the list headers and the tables of lists.
  std::size_t posting_bytes() const;

 private:
  // One word's postings, by increasing entry id, in one allocation: 4 bytes
  // each, the distance of its id from the previous one's minus one (the
  // first: its id) in 16 bits and its weight's 16-bit code (EncodeWeight in
  // place_index.cc); a distance of 65535 or more takes 4 bytes more. The
  // allocation's size is a function of the bytes used (CapacityFor), 1/16 to
  // 1/8 above them.
  class PostingList {
   public:
    PostingList() = default;
    PostingList(const PostingList&) = delete;
    PostingList& operator=(const PostingList&) = delete;
    ~PostingList();

    bool empty() const { return size_ == 0; }
    std::uint32_t size() const { return size_; }
    const std::uint8_t* data() const { return data_; }
    // Id of the last posting; valid unless empty().
    std::uint32_t last() const { return last_; }
    // Bytes allocated.
    std::size_t capacity() const;
    // Appends a posting above last(); grows the allocation as needed.
    void Append(std::uint32_t entry, std::uint16_t weight);
    // Grows the allocation to hold `bytes` more, then appends without checks
    // (AppendReserved) until they are used: a batch's exact size.
    void Reserve(std::size_t bytes);
    void AppendReserved(std::uint32_t entry, std::uint16_t weight);
    // Removes the posting of `entry`; false when there is none.
    bool Remove(std::uint32_t entry);

   private:
    void Resize(std::size_t bytes);

    std::uint8_t* data_ = nullptr;
    std::uint32_t size_ = 0;  // Bytes used.
    std::uint32_t last_ = 0;
  };
  static constexpr unsigned kChunkBits = 12;
  static constexpr std::size_t kWordsPerChunk = std::size_t{1} << kChunkBits;
  using PostingChunk = std::array<PostingList, kWordsPerChunk>;

  // Indexes one entry's words; mutex_ held.
  void InsertLocked(EntryId id, const PlaceEntryPtr& entry);
  // The words of a batch of entries (their lists reserved); mutex_ held.
  void InsertStagedLocked(const std::vector<std::pair<EntryId, PlaceEntryPtr>>& entries);
  // Records `id` among unbounded_entries_ when one of its weights has no code.
  void NoteUnboundedLocked(EntryId id, const BowVector& bow);
  // The list of `word`, made (with its chunk) if needed.
  PostingList& Postings(WordId word);
  // The list of `word`, or null when it has none.
  const PostingList* FindPostings(WordId word) const;
  // The query of a type whose score is a sum over common words (all but KL).
  template <ScoringType kType>
  std::vector<DatabaseQueryResult> QuerySum(const BowVector& query,
                                            const DatabaseQueryOptions& options,
                                            EntryId limit) const;
  // The KL query: every entry sharing a word is scored from its vector.
  std::vector<DatabaseQueryResult> QueryDivergence(const BowVector& query,
                                                   const DatabaseQueryOptions& options,
                                                   EntryId limit) const;

  const std::uint32_t vocabulary_checksum_;
  const ScoringType scoring_;
  mutable std::shared_mutex mutex_;           // Guards the state below.
  std::map<EntryId, PlaceEntryPtr> entries_;  // Live entries by id.
  EntryId next_id_ = 0;                       // One past the largest id ever indexed.
  // Posting lists by word id: chunks of kWordsPerChunk lists made on first
  // use, so a large word id costs one chunk, not a list per smaller id.
  std::vector<std::unique_ptr<PostingChunk>> inverted_;
  // Live entries with a weight outside the codes' range (negative, tiny or
  // huge), by increasing id: their scores have no bound from the codes, so
  // they are always scored from their vectors.
  std::vector<std::uint32_t> unbounded_entries_;
};

// The snapshot file of a place database (docs/formats.md, "Place database
// snapshot"), written as a stream: header, entries, count, CRC-32C.
class SnapshotEncoder {
 public:
  using Sink = std::function<void(const std::uint8_t* data, std::size_t size)>;
  // Writes the header: ids of the snapshot end at `next_id`.
  SnapshotEncoder(Sink sink, std::uint32_t vocabulary_checksum, ScoringType scoring,
                  EntryId next_id);
  // Entries must come by increasing id, below next_id.
  void Add(EntryId id, const PlaceEntry& entry);
  // Writes the entry count and the checksum.
  void Finish();
  std::uint64_t bytes() const { return bytes_; }

 private:
  void Flush();

  Sink sink_;
  std::vector<std::uint8_t> buffer_;
  std::uint32_t crc_ = 0;
  std::uint64_t count_ = 0;
  std::uint64_t bytes_ = 0;
};

// Streams every entry of `index` with id < end into `encoder`, a few at a
// time: the index's lock is held only while a batch of pointers is taken, so
// inserts, erases and queries go on meanwhile. An entry erased during the walk
// may be left out (the log after the snapshot point holds its erase).
void EncodeSnapshot(const PlaceIndex& index, EntryId end, SnapshotEncoder& encoder);

// Decodes a snapshot (versions 1-4), verifying its checksum before anything
// is allocated from it; when it belongs to `vocabulary`, every word id is
// checked against that vocabulary's word count. Sets `largest` to the largest
// word id read (nullopt without any). Throws Error (kCorrupt) naming `source`
// and the offset or field at fault.
std::unique_ptr<PlaceIndex> DecodeSnapshot(const std::uint8_t* data, std::size_t size,
                                           const std::string& source,
                                           const std::optional<VocabularyWords>& vocabulary = {},
                                           std::optional<StoredWord>* largest = nullptr);

}  // namespace hbrb
