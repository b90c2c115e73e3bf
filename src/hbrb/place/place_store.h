// A place database: the one owner of its write path. An add is given its id,
// encoded, appended to the write-ahead log, applied to the in-memory index and
// answered once durable; the log knows nothing of the index, the index nothing
// of the log. Durable stores keep <dir>/<name>.hbrbdb (a snapshot) and
// <dir>/<name>.wal (the mutations since); a store without a directory lives in
// memory only.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <exception>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "hbrb/place/place_index.h"
#include "hbrb/place/record_log.h"

namespace hbrb {

struct PlaceStoreOptions {
  SyncPolicy sync = SyncPolicy::kGroupCommit;  // When an acknowledged mutation is on disk.
  // The log is compacted into a new snapshot (in the background) once it is
  // longer than this and than the snapshot, so that recovery replays at most
  // about one snapshot.
  std::uint64_t compact_log_bytes = 64u << 20;
  std::size_t max_record_bytes = 64u << 20;    // Largest mutation record (one add).
  std::size_t max_entries = 10'000'000;        // Live entries at most (adds beyond are refused).
  std::size_t max_metadata_bytes = 64u << 10;  // Metadata bytes of one entry at most.
  // Throws Error (kInvalidArgument) naming the field out of range.
  void Check() const;
};

// How snapshots are written: they share the disk with every database's log
// syncs, which acknowledgements wait for.
struct CompactionOptions {
  // A snapshot is written and handed to the disk (and waited for) this many
  // bytes at a time: a log sync arriving meanwhile queues behind one piece.
  std::size_t write_piece_bytes = 1u << 20;
  // Before each piece the writer steps aside for the log syncs running or
  // queued at that moment, for this long at most (0: never). Off by
  // default: on the benchmark's disk it made compactions 2.5x longer without
  // lowering the acknowledgements' p99 (place_store_bench).
  std::uint32_t max_yield_ms = 0;
  // Snapshot bytes written per second at most (0: no limit). At 64 MiB/s a
  // 1.1 GB snapshot takes about 17 s instead of 2.5-5 s, and the other
  // databases' add p99 stays within 2x of its idle value
  // (place_store_bench); the log grows meanwhile, as it does during any
  // compaction.
  std::uint64_t max_bytes_per_second = std::uint64_t{64} << 20;
  // The background compaction thread runs at nice 10 and in the idle I/O
  // class (Linux; elsewhere, or when the kernel refuses, it stays at the
  // process's priority: StoreResources::priority() says which).
  bool background_priority = true;
  // Throws Error (kInvalidArgument) naming the field out of range.
  void Check() const;
};

// What Open found.
struct StoreRecovery {
  std::string snapshot_path;         // Snapshot read.
  std::size_t snapshot_entries = 0;  // Entries it held.
  std::size_t replayed_adds = 0;     // Logged adds applied over it.
  std::size_t replayed_erases = 0;   // Logged erases applied over it.
  std::size_t skipped_records = 0;   // Logged mutations the snapshot already held.
  RecoveryReport log;                // The log: records read, torn or corrupt tail dropped.
  // A compaction a crash interrupted: the newer log segment found, replayed
  // after the log, and folded into a new snapshot before serving.
  std::optional<RecoveryReport> next_log;
  // The largest word id in the snapshot and the logs, and where it is.
  std::optional<StoredWord> largest_word;
};

class PlaceStore;

// What every durable store of a server shares: the log threads and file
// descriptors, and one background thread that compacts the stores in turn.
class StoreResources {
 public:
  explicit StoreResources(const LogResourcesOptions& log_options = {},
                          const CompactionOptions& compaction = {});
  ~StoreResources();  // Waits for a compaction in progress; queued ones are dropped.
  StoreResources(const StoreResources&) = delete;
  StoreResources& operator=(const StoreResources&) = delete;

  // The resources of stores opened without any (tests and tools).
  static std::shared_ptr<StoreResources> Default();

  const std::shared_ptr<LogResources>& logs() const { return logs_; }
  const CompactionOptions& compaction_options() const { return compaction_; }
  // The priority the compaction thread runs at, e.g. "nice 10, best-effort
  // I/O level 7", or why it could not be lowered.
  std::string priority() const;
  std::uint64_t compactions() const { return compactions_; }
  // Blocks until no compaction is queued or running (tests, benchmarks).
  void WaitIdle();

 private:
  friend class PlaceStore;
  void ScheduleCompaction(std::weak_ptr<PlaceStore> store);
  void CompactionLoop();

  const std::shared_ptr<LogResources> logs_;
  const CompactionOptions compaction_;
  mutable std::mutex mutex_;
  std::string priority_;  // Guarded by mutex_; set by the thread as it starts.
  std::condition_variable work_;
  std::condition_variable idle_;
  std::deque<std::weak_ptr<PlaceStore>> queue_;
  bool busy_ = false;
  bool stopping_ = false;
  std::atomic<std::uint64_t> compactions_{0};
  std::thread thread_;
};

// Thread-safe: any number of concurrent queries; mutations serialise among
// themselves only while their id is taken and their record appended (not
// while they wait to be durable). Entries are numbered 0, 1, 2, ... in order
// of addition; erased ids are never reused. Every store belongs to one
// vocabulary (its checksum); callers must only pass vectors made by it.
//
// Logged mutations carry their entry ids, so replaying the log over a
// snapshot taken at any point of it gives the same database. A compaction
// starts a new log segment (<name>.wal.next) at the snapshot point, writes the
// snapshot from the live index without holding writers (entries are
// immutable), then lets the new segment take the log's name; a crash at any
// step loses and duplicates nothing.
class PlaceStore : public std::enable_shared_from_this<PlaceStore> {
 public:
  // Gets the id of the entry added or erased, and the failure that kept the
  // mutation from being durable (nullptr once it is).
  using CommitCallback = std::function<void(EntryId id, std::exception_ptr failure)>;

  // A store in memory only.
  PlaceStore(std::uint32_t vocabulary_checksum, ScoringType scoring,
             const PlaceStoreOptions& options = {});
  // Creates a new, empty durable store (replacing logs left without a
  // snapshot). Throws Error: kAlreadyExists when the snapshot exists, kIo /
  // kResourceExhausted when the files cannot be written.
  static std::shared_ptr<PlaceStore> Create(const std::string& dir, const std::string& name,
                                            std::uint32_t vocabulary_checksum, ScoringType scoring,
                                            const PlaceStoreOptions& options = {},
                                            std::shared_ptr<StoreResources> resources = nullptr);
  // Recovers a durable store: the snapshot and the log are read through
  // mappings (not copied into memory), every count and id checked before it
  // is used (word ids against `vocabulary`'s word count when the store
  // belongs to it, else against kMaxWords); a torn or corrupt log tail is
  // truncated (described in `recovery`). Throws Error naming the file: kNotFound
  // without a snapshot, kCorrupt (naming the offset) for a damaged snapshot or
  // a checksummed log record that does not decode, kIo.
  static std::shared_ptr<PlaceStore> Open(const std::string& dir, const std::string& name,
                                          const PlaceStoreOptions& options = {},
                                          std::shared_ptr<StoreResources> resources = nullptr,
                                          StoreRecovery* recovery = nullptr,
                                          const std::optional<VocabularyWords>& vocabulary = {});
  // Deletes the files of a store (the snapshot first: a crash in between
  // leaves only logs, which Open ignores and Create replaces).
  static void Remove(const std::string& dir, const std::string& name);
  static std::string SnapshotPath(const std::string& dir, const std::string& name);
  static std::string LogPath(const std::string& dir, const std::string& name);
  static std::string NextLogPath(const std::string& dir, const std::string& name);

  ~PlaceStore();
  PlaceStore(const PlaceStore&) = delete;
  PlaceStore& operator=(const PlaceStore&) = delete;

  std::uint32_t vocabulary_checksum() const { return index_->vocabulary_checksum(); }
  ScoringType scoring() const { return index_->scoring(); }
  bool durable() const { return !dir_.empty(); }
  const PlaceStoreOptions& options() const { return options_; }

  // Adds a vector (sorted by word, as Transform makes it; validated: throws
  // Error kInvalidArgument otherwise) and returns its id once durable.
  // `geometry` is opaque bytes kept with the entry (e.g. its keypoints and
  // descriptors) that, unlike the metadata, query results do not carry.
  // Throws Error kResourceExhausted naming the limit (max_entries,
  // max_metadata_bytes, max_record_bytes, a full disk), kIo for a failed log.
  EntryId Add(BowVector bow, EntryMetadata metadata = {}, std::string geometry = {});
  // Removes an entry; throws Error (kNotFound) when there is no such entry.
  void Erase(EntryId id);
  // Add and Erase that do not wait for durability: they apply the mutation and
  // return (throwing as Add and Erase for a refused one, when `committed` is
  // never called); `committed` runs once it is durable, or with the failure,
  // on this thread or a log sync thread.
  EntryId AddDeferred(BowVector bow, EntryMetadata metadata, std::string geometry,
                      CommitCallback committed);
  void EraseDeferred(EntryId id, CommitCallback committed);

  // The index's queries (see PlaceIndex).
  std::vector<DatabaseQueryResult> Query(const BowVector& query,
                                         const DatabaseQueryOptions& options = {}) const {
    return index_->Query(query, options);
  }
  // The geometry bytes of an entry (empty when it was added without); nullopt
  // when there is no such entry.
  std::optional<std::string> Geometry(EntryId id) const;
  std::size_t size() const { return index_->size(); }
  EntryId next_id() const;
  bool Contains(EntryId id) const { return index_->Contains(id); }
  const PlaceIndex& index() const { return *index_; }
  // The largest word id Open read from the files, and where (nullopt for a
  // new store, one in memory, or files without words). Adds since are not
  // counted: their callers check them against the vocabulary.
  const std::optional<StoredWord>& largest_stored_word() const { return largest_stored_word_; }

  // Writes a snapshot now, on the caller's thread (as the background
  // compaction does), and shortens the log to the mutations made meanwhile.
  // Throws Error (kIo / kResourceExhausted); the store stays as durable as
  // before when it fails. A no-op in memory.
  void Compact();
  // Queues a compaction on the resources' background thread, however long
  // the log (returns at once; a no-op in memory or when one is queued).
  void CompactInBackground();
  // Refuses every later mutation with Error (kNotFound) and waits for a
  // compaction in progress: the store is being dropped, its files can go.
  void Close();

  std::uint64_t log_bytes() const;
  std::uint64_t snapshot_bytes() const { return snapshot_bytes_; }
  std::uint64_t compactions() const { return compactions_; }
  // The last background compaction's failure; empty when it succeeded.
  std::string compaction_error() const;

  // A whole snapshot in memory, and a memory-only store made from one (tools,
  // tests). Deserialize throws Error (kCorrupt) naming `source`.
  std::vector<std::uint8_t> Serialize() const;
  static std::shared_ptr<PlaceStore> Deserialize(const std::uint8_t* data, std::size_t size,
                                                 const std::string& source,
                                                 const PlaceStoreOptions& options = {});

 private:
  friend class StoreResources;
  PlaceStore(std::unique_ptr<PlaceIndex> index, std::string dir, std::string name,
             const PlaceStoreOptions& options, std::shared_ptr<StoreResources> resources);

  // Takes an id, appends, applies. Sets the log and sequence to wait for
  // (null log: nothing to wait for).
  EntryId ApplyAdd(BowVector bow, EntryMetadata metadata, std::string geometry,
                   std::shared_ptr<RecordLog>* log, std::uint64_t* sequence);
  void ApplyErase(EntryId id, std::shared_ptr<RecordLog>* log, std::uint64_t* sequence);
  void CheckOpenLocked() const;
  void MaybeScheduleCompaction();
  void RunScheduledCompaction();
  // Compaction with compaction_mutex_ held.
  void CompactLocked();
  // Writes a snapshot of the entries below `end` and commits it.
  void WriteSnapshot(EntryId end);
  // Applies one logged mutation during recovery: record `record` of `path`,
  // its payload at byte `offset` of the file.
  void Replay(std::string_view payload, const std::string& path, std::size_t record,
              std::uint64_t offset, StoreRecovery* found);
  void IndexReplayedAdds();

  const std::unique_ptr<PlaceIndex> index_;
  const std::string dir_;  // Empty in memory.
  const std::string name_;
  const PlaceStoreOptions options_;
  const std::shared_ptr<StoreResources> resources_;  // Null in memory.
  std::uint32_t word_limit_ = kMaxWords;             // Word ids of adds are below this.
  std::optional<StoredWord> largest_stored_word_;    // Set by Open only.
  // Adds replayed by Open, indexed in batches (before an erase and at the end
  // of each log segment).
  std::vector<std::pair<EntryId, PlaceEntryPtr>> replayed_adds_;

  mutable std::mutex write_mutex_;  // Held while an id is taken and its record appended.
  EntryId next_id_ = 0;
  bool closed_ = false;
  std::shared_ptr<RecordLog> log_;  // The current segment; null in memory.

  std::mutex compaction_mutex_;  // One compaction at a time; guards the two below.
  // A compaction swapped segments but has not written its snapshot yet: the
  // current segment is <name>.wal.next, its snapshot point pending_end_.
  bool pending_segment_ = false;
  EntryId pending_end_ = 0;
  std::atomic<bool> compaction_scheduled_{false};
  std::atomic<std::uint64_t> snapshot_bytes_{0};
  std::atomic<std::uint64_t> compactions_{0};
  mutable std::mutex error_mutex_;
  std::string compaction_error_;
};

}  // namespace hbrb
