// A place database: bag-of-words vectors of images indexed by word, answering
// "which earlier images look like this one" (DBoW2's Database semantics).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <exception>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <shared_mutex>
#include <string>
#include <unordered_map>
#include <vector>

#include "hbrb/core/types.h"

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

// Thread-safe: any number of concurrent queries; adds and erases serialise
// with each other and with queries (a reader-writer lock). Entries are
// numbered 0, 1, 2, ... in order of addition; erased ids are never reused.
// Every database belongs to one vocabulary (its checksum); callers must only
// pass vectors made by it.
//
// Mutations are funnelled through Add and Erase, each a self-contained record
// passed to a MutationListener before it is applied, so that a write-ahead log
// can be attached without changing callers.
class Database {
 public:
  // Write-ahead hook. OnAdd/OnErase run in mutation order, with other
  // mutations held off, before the mutation is applied: throwing refuses it
  // (nothing changes and the caller sees the exception). Commit runs after the
  // mutation is applied and visible, outside the lock, with the ticket OnAdd
  // or OnErase returned; Add and Erase return only after Commit does. When
  // Commit throws, the caller sees the exception although the mutation stays
  // applied in memory: the listener must then refuse every later mutation.
  class MutationListener {
   public:
    virtual ~MutationListener() = default;
    virtual std::uint64_t OnAdd(EntryId id, const BowVector& bow, const EntryMetadata& metadata,
                                const std::string& geometry) = 0;
    virtual std::uint64_t OnErase(EntryId id) = 0;
    virtual void Commit(std::uint64_t ticket) = 0;
    // Commit without blocking: `done` gets nullptr once the mutation is
    // durable, or the failure. The default runs Commit and then `done`.
    virtual void CommitDeferred(std::uint64_t ticket, std::function<void(std::exception_ptr)> done);
  };

  // Gets the id of the entry added or erased, and the failure that kept the
  // mutation from being durable (nullptr once it is).
  using CommitCallback = std::function<void(EntryId id, std::exception_ptr failure)>;

  // `scoring` is the vocabulary's scoring type, used for every query.
  Database(std::uint32_t vocabulary_checksum, ScoringType scoring);
  Database(const Database&) = delete;
  Database& operator=(const Database&) = delete;

  std::uint32_t vocabulary_checksum() const { return vocabulary_checksum_; }
  ScoringType scoring() const { return scoring_; }

  // Adds a vector (sorted by word, as Transform makes it; validated: throws
  // Error kInvalidArgument otherwise) and returns its id. `geometry` is opaque
  // bytes kept with the entry (e.g. its keypoints and descriptors) that, unlike
  // the metadata, query results do not carry.
  EntryId Add(BowVector bow, EntryMetadata metadata = {}, std::string geometry = {});
  // Removes an entry; throws Error (kNotFound) when there is no such entry.
  void Erase(EntryId id);
  // Add and Erase that do not wait for durability: they apply the mutation and
  // return (throwing as Add and Erase for a refused one, when `committed` is
  // never called); `committed` runs once it is durable, or with the failure,
  // on this thread or the listener's (without a listener: at once).
  EntryId AddDeferred(BowVector bow, EntryMetadata metadata, std::string geometry,
                      CommitCallback committed);
  void EraseDeferred(EntryId id, CommitCallback committed);
  // Entries sharing at least one word with `query`, best first, ties by
  // increasing id. Best is the highest score, except for KL (a divergence)
  // where it is the lowest; min_score does not apply to KL.
  std::vector<DatabaseQueryResult> Query(const BowVector& query,
                                         const DatabaseQueryOptions& options = {}) const;
  // The geometry bytes of an entry (empty when it was added without); nullopt
  // when there is no such entry.
  std::optional<std::string> Geometry(EntryId id) const;

  // Recovery: re-apply a logged mutation, without the listener. Idempotent
  // over a snapshot taken at any point of the log: an add whose id is below
  // next_id() and an erase of an absent entry change nothing (and return
  // false). Throws Error (kInvalidArgument) for an invalid vector.
  bool RestoreAdd(EntryId id, BowVector bow, EntryMetadata metadata, std::string geometry);
  bool RestoreErase(EntryId id);

  std::size_t size() const;
  EntryId next_id() const;
  bool Contains(EntryId id) const;

  // Installs a listener (nullptr removes it). Not owned.
  void SetMutationListener(MutationListener* listener);

  // A self-describing snapshot (magic, version, checksum) of the whole
  // database, and its inverse. Deserialize throws Error (kCorrupt) naming
  // `source` and the offset at fault.
  std::vector<std::uint8_t> Serialize() const;
  // Serialize, then `persist(snapshot)`, with mutations held off throughout
  // (queries go on): no mutation can fall between the snapshot and whatever
  // `persist` does (e.g. emptying a log the snapshot makes redundant).
  void Checkpoint(const std::function<void(const std::vector<std::uint8_t>&)>& persist) const;
  static std::unique_ptr<Database> Deserialize(const std::uint8_t* data, std::size_t size,
                                               const std::string& source);

 private:
  struct Entry {
    BowVector bow;
    EntryMetadata metadata;
    std::string geometry;
  };
  // 12 bytes: the index is most of a database's memory and of a query's reads.
  struct __attribute__((packed)) Posting {
    std::uint32_t entry;
    double value;
  };

  // Applies an add / erase; returns the listener's ticket (0 without one).
  std::uint64_t ApplyAdd(BowVector bow, EntryMetadata metadata, std::string geometry, EntryId* id,
                         MutationListener** listener);
  std::uint64_t ApplyErase(EntryId id, MutationListener** listener);
  // Hands a deferred mutation's ticket to the listener (or reports it at once).
  static void CommitLater(MutationListener* listener, std::uint64_t ticket, EntryId id,
                          CommitCallback committed);
  void InsertLocked(EntryId id, BowVector bow, EntryMetadata metadata, std::string geometry);
  void EraseLocked(std::map<EntryId, Entry>::iterator entry);
  std::vector<std::uint8_t> SerializeLocked() const;

  const std::uint32_t vocabulary_checksum_;
  const ScoringType scoring_;
  mutable std::mutex write_mutex_;    // Held by a mutation (and a checkpoint) throughout.
  mutable std::shared_mutex mutex_;   // Guards the state below.
  std::map<EntryId, Entry> entries_;  // Live entries by id.
  EntryId next_id_ = 0;               // Id of the next add.
  // Posting lists by word id, each by increasing entry id: chunks of
  // kWordsPerChunk lists made on first use, so a large word id costs one
  // chunk, not a list per smaller id.
  static constexpr unsigned kChunkBits = 12;
  static constexpr std::size_t kWordsPerChunk = std::size_t{1} << kChunkBits;
  using PostingChunk = std::array<std::vector<Posting>, kWordsPerChunk>;
  // The list of `word`, made (with its chunk) if needed.
  std::vector<Posting>& Postings(WordId word) {
    const std::size_t chunk = word >> kChunkBits;
    if (chunk >= inverted_.size()) inverted_.resize(chunk + 1);
    if (!inverted_[chunk]) inverted_[chunk] = std::make_unique<PostingChunk>();
    return (*inverted_[chunk])[word & (kWordsPerChunk - 1)];
  }
  // The list of `word`, or null when it has none.
  const std::vector<Posting>* FindPostings(WordId word) const {
    const std::size_t chunk = word >> kChunkBits;
    if (chunk >= inverted_.size() || !inverted_[chunk]) return nullptr;
    return &(*inverted_[chunk])[word & (kWordsPerChunk - 1)];
  }
  std::vector<std::unique_ptr<PostingChunk>> inverted_;
  MutationListener* listener_ = nullptr;
};

}  // namespace hbrb
