// A place database that survives restarts and crashes: a snapshot file and a
// write-ahead log of the mutations made since, side by side in one directory.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>

#include "hbrb/place/database.h"
#include "hbrb/place/record_log.h"

namespace hbrb {

struct DurabilityOptions {
  SyncPolicy sync = SyncPolicy::kGroupCommit;  // When an acknowledged mutation is on disk.
  // The log is compacted into a new snapshot once it is longer than this and
  // than the snapshot, so that recovery replays at most about one snapshot.
  std::uint64_t compact_log_bytes = 64u << 20;
  std::size_t max_record_bytes = 64u << 20;  // Largest mutation record (one add).
};

// What Open found.
struct DatabaseRecovery {
  std::string snapshot_path;         // Snapshot read.
  std::size_t snapshot_entries = 0;  // Entries it held.
  std::size_t replayed_adds = 0;     // Logged adds applied over it.
  std::size_t replayed_erases = 0;   // Logged erases applied over it.
  std::size_t skipped_records = 0;   // Logged mutations the snapshot already held.
  RecoveryReport log;                // The log: records read, torn or corrupt tail dropped.
};

// Files: <dir>/<name>.hbrbdb, a Database::Serialize snapshot written
// atomically, and <dir>/<name>.wal, a RecordLog of the mutations since. Every
// Add or Erase of database() is logged before it is applied and returns once
// its record is durable under the sync policy (a failure to log or sync
// reaches the caller as an Error: kResourceExhausted for a full disk, kIo
// otherwise; after a failed sync every later mutation fails too). Logged
// mutations carry their entry ids, so replaying the log over a snapshot taken
// at any point of it gives the same database: a crash between writing a
// snapshot and emptying the log loses and duplicates nothing.
class DurableDatabase final : public std::enable_shared_from_this<DurableDatabase>,
                              private Database::MutationListener {
 public:
  // Creates a new, empty database (replacing a log left without a snapshot).
  // Throws Error: kAlreadyExists when the snapshot exists, kIo /
  // kResourceExhausted when the files cannot be written.
  static std::shared_ptr<DurableDatabase> Create(const std::string& dir, const std::string& name,
                                                 std::uint32_t vocabulary_checksum,
                                                 ScoringType scoring,
                                                 const DurabilityOptions& options = {});
  // Recovers a database: loads the snapshot, replays the log over it and
  // truncates a torn or corrupt log tail (described in `recovery`). Throws
  // Error naming the file: kNotFound without a snapshot, kCorrupt for a
  // damaged snapshot (or a checksummed log record that does not decode), kIo.
  static std::shared_ptr<DurableDatabase> Open(const std::string& dir, const std::string& name,
                                               const DurabilityOptions& options = {},
                                               DatabaseRecovery* recovery = nullptr);
  // Deletes the files of a database (the snapshot first: a crash in between
  // leaves only a log, which Open ignores and Create replaces).
  static void Remove(const std::string& dir, const std::string& name);
  static std::string SnapshotPath(const std::string& dir, const std::string& name);
  static std::string LogPath(const std::string& dir, const std::string& name);

  ~DurableDatabase() override;
  DurableDatabase(const DurableDatabase&) = delete;
  DurableDatabase& operator=(const DurableDatabase&) = delete;

  // The database; it keeps this object alive (aliasing shared_ptr).
  std::shared_ptr<Database> database();
  // Writes a snapshot of the current state and empties the log, holding
  // mutations off meanwhile. Throws Error (kIo / kResourceExhausted); the
  // database stays as durable as before when it fails.
  void Compact();
  // Refuses every later mutation with Error (kNotFound) and stops compactions
  // (waiting for one in progress): the database is being dropped, its files
  // can go.
  void MarkDropped();

  std::uint64_t log_bytes() const;
  std::uint64_t snapshot_bytes() const;
  // The last automatic compaction's failure; empty when it succeeded.
  std::string compaction_error() const;

 private:
  DurableDatabase(std::string dir, std::string name, const DurabilityOptions& options);

  std::uint64_t OnAdd(EntryId id, const BowVector& bow, const EntryMetadata& metadata,
                      const std::string& geometry) override;
  std::uint64_t OnErase(EntryId id) override;
  void Commit(std::uint64_t ticket) override;
  void CommitDeferred(std::uint64_t ticket, std::function<void(std::exception_ptr)> done) override;
  void CheckWritable() const;
  void CompactIfDue();
  void CompactLocked();

  const std::string dir_;
  const std::string name_;
  const DurabilityOptions options_;
  std::unique_ptr<Database> database_;
  std::unique_ptr<RecordLog> log_;
  std::atomic<bool> dropped_{false};
  std::atomic<std::uint64_t> snapshot_bytes_{0};
  std::mutex compaction_mutex_;  // One compaction at a time.
  mutable std::mutex error_mutex_;
  std::string compaction_error_;
};

}  // namespace hbrb
