// An append-only log of checksummed records: the write-ahead log under the
// durable place stores. The log knows nothing of what its records mean.
#pragma once

#include <array>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <exception>
#include <functional>
#include <list>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <thread>
#include <utility>
#include <vector>

#include "hbrb/util/error.h"
#include "hbrb/util/histogram.h"

namespace hbrb {

// When an appended record reaches the disk.
enum class SyncPolicy {
  kEveryWrite,   // Every append is followed by its own fdatasync.
  kGroupCommit,  // Appenders waiting together share one fdatasync.
  kNone,         // Left to the operating system (tests and benchmarks only).
};

struct RecordLogOptions {
  SyncPolicy sync = SyncPolicy::kGroupCommit;  // Durability policy.
  std::size_t max_record_bytes = 256u << 20;   // Larger records are refused (and, on
                                               // recovery, taken for corruption).
};

// What Open found in an existing log.
struct RecoveryReport {
  std::size_t records = 0;          // Intact records replayed.
  std::uint64_t valid_bytes = 0;    // Bytes kept.
  std::uint64_t dropped_bytes = 0;  // Bytes of a torn or corrupt tail, truncated away.
  std::string reason;               // Why the tail was dropped; empty when nothing was.
  std::string saved_tail_path;      // Where the dropped bytes were copied before truncation.
};

// Bucket bounds of the fdatasync latency (seconds) and batch size (records)
// histograms.
inline constexpr std::array<double, 14> kSyncSecondsBounds = {
    0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5};
inline constexpr std::array<double, 12> kSyncBatchBounds = {0,  1,  2,   4,   8,    16,
                                                            32, 64, 128, 256, 1024, 4096};

struct LogResourcesOptions {
  // Threads running the group commits (fdatasync and acknowledgements) of
  // every log that shares these resources: syncs of different files cannot be
  // shared, so several run at once (they wait on the disk, not the CPU).
  int sync_threads = 4;
  // Log files kept open at once; a log whose every record is durable is closed
  // when more are open, and reopened by its next append. Logs with records
  // waiting for a sync stay open, so the cap can be passed for a moment.
  // 0: a quarter of the process's descriptor limit (RLIMIT_NOFILE), 16 to
  // 1024, leaving the rest to sockets and other files.
  std::size_t max_open_files = 0;
  // Throws Error (kInvalidArgument) naming the field out of range.
  void Check() const;
};

class RecordLog;

// The threads and file descriptors shared by many logs (all the databases of
// a server): a bounded number of each, however many logs there are.
// Thread-safe; must outlive its logs (they hold it by shared_ptr).
class LogResources {
 public:
  explicit LogResources(const LogResourcesOptions& options = {});
  ~LogResources();
  LogResources(const LogResources&) = delete;
  LogResources& operator=(const LogResources&) = delete;

  // The resources of logs opened without any (tests and tools).
  static std::shared_ptr<LogResources> Default();

  const LogResourcesOptions& options() const { return options_; }
  std::size_t open_files() const;
  // Group-commit rounds run and fdatasyncs issued, over every log.
  std::uint64_t sync_rounds() const;
  // The successful fdatasyncs of every log, one value each: its latency in
  // seconds, and the records it made durable (the group commit's batch; 0
  // when another sync had covered them).
  using SyncSeconds = AtomicHistogram<kSyncSecondsBounds>;
  using SyncBatch = AtomicHistogram<kSyncBatchBounds>;
  SyncSeconds::Snapshot sync_seconds() const { return sync_seconds_.Read(); }
  SyncBatch::Snapshot sync_batch() const { return sync_batch_.Read(); }
  // Blocks until the fdatasyncs of logs running or queued at the call have
  // finished, for `max_wait` at most (a background writer stepping aside for
  // the syncs acknowledgements wait on). Returns at once when there are none.
  void WaitForPendingSyncs(std::chrono::milliseconds max_wait);

 private:
  friend class RecordLog;
  using LruList = std::list<RecordLog*>;

  // A log needs a group commit; runs on a sync thread soon.
  void ScheduleSync(std::shared_ptr<RecordLog> log);
  // A log opened its file (made most recent; never closed by this call) /
  // appended (made most recent) / is going away (its file is closed).
  void NoteOpened(RecordLog* log);
  void NoteUsed(RecordLog* log);
  void Forget(RecordLog* log);
  // Closes idle logs, least recently used first, while over the cap.
  void TrimLocked(RecordLog* keep);
  void Trim();
  void SyncLoop();

  const LogResourcesOptions options_;
  mutable std::mutex sync_mutex_;
  std::condition_variable sync_work_;
  std::deque<std::shared_ptr<RecordLog>> sync_queue_;
  std::vector<std::thread> sync_threads_;
  bool stopping_ = false;
  std::uint64_t sync_rounds_ = 0;
  SyncSeconds sync_seconds_;
  SyncBatch sync_batch_;
  mutable std::mutex files_mutex_;
  LruList open_;  // Logs with an open file, most recently used first.
  // fdatasyncs in progress (by sync threads or WaitDurable callers) and
  // finished, for WaitForPendingSyncs.
  std::mutex flight_mutex_;
  std::condition_variable flight_done_;
  std::uint64_t syncs_in_flight_ = 0;
  std::uint64_t syncs_landed_ = 0;
};

// Record framing, little-endian: u32 payload length, u32 CRC-32C over the
// length field and the payload, then the payload. A record is valid only
// whole; the first invalid one ends the log.
//
// Thread-safe. Append returns once the record is written to the file (in
// order); WaitDurable(sequence) returns once it is on disk under the policy;
// WhenDurable(sequence, done) calls `done` then, without blocking its caller.
class RecordLog : public std::enable_shared_from_this<RecordLog> {
 public:
  using ReplayFn = std::function<void(std::string_view payload)>;
  // Gets the sync failure, or nullptr once the record is durable.
  using DurableCallback = std::function<void(std::exception_ptr failure)>;

  // Opens or creates the log at `path` (0600; a created file's directory
  // entry is made durable), replays every intact record through `replay` in
  // order, reading the file through a mapping, truncates a torn or corrupt
  // tail (after copying it to <path>.dropped-at-<offset>) and describes it in
  // `report`. Throws Error (kIo) naming the file when it cannot be opened,
  // read or truncated; what `replay` throws passes through.
  static std::shared_ptr<RecordLog> Open(const std::string& path, const RecordLogOptions& options,
                                         const ReplayFn& replay, RecoveryReport* report,
                                         std::shared_ptr<LogResources> resources = nullptr);
  ~RecordLog();
  RecordLog(const RecordLog&) = delete;
  RecordLog& operator=(const RecordLog&) = delete;

  // Writes one record; returns its sequence number (increasing, in file order).
  // Throws Error (kIo, or kResourceExhausted for a full disk) when the write
  // fails: the partial frame is cut off and the log stays usable; only when
  // that cut fails too (or an fdatasync has failed) is the log unusable, every
  // later call then failing with the first error. Throws kResourceExhausted
  // for a record over max_record_bytes, without writing anything.
  std::uint64_t Append(std::string_view payload);
  // Blocks until record `sequence` is durable under the policy. Throws Error
  // (kIo) when the sync failed.
  void WaitDurable(std::uint64_t sequence);
  // Calls `done` once record `sequence` is durable under the policy, or with
  // the failure when the sync failed: at once on the caller's thread when it
  // already is (always, under kEveryWrite and kNone), else from a sync thread
  // of the log's resources, which shares one fdatasync among every record
  // waiting. `done` must not block for long (it holds up the callbacks after
  // it).
  void WhenDurable(std::uint64_t sequence, DurableCallback done);
  // Append and WaitDurable.
  std::uint64_t AppendDurable(std::string_view payload);
  // Every record appended so far is durable (or the log has failed).
  void Flush();
  // Renames the file (e.g. a new segment taking the place of the old one),
  // durably. Throws Error (kIo).
  void RenameTo(const std::string& path);

  std::uint64_t size_bytes() const;
  std::uint64_t last_sequence() const;
  std::string path() const;
  bool is_open() const;

 private:
  friend class LogResources;
  RecordLog(std::string path, const RecordLogOptions& options, std::uint64_t size,
            std::shared_ptr<LogResources> resources);
  // Opens the file if it is closed. Throws Error (kIo).
  void EnsureOpenLocked();
  void SyncLocked(std::unique_lock<std::mutex>& lock);
  // One group commit: syncs what the waiters need and calls them back. True
  // when waiters remain (another round is needed).
  bool RunSyncRound();
  // Closes the file when every record is durable and nobody waits; false when
  // the log is busy (or its lock is held).
  bool TryCloseIdle();

  std::string path_;
  const RecordLogOptions options_;
  const std::shared_ptr<LogResources> resources_;
  mutable std::mutex mutex_;
  std::condition_variable synced_;
  int fd_ = -1;                          // -1 while closed.
  LogResources::LruList::iterator lru_;  // Its place in resources_->open_ while open.
  std::uint64_t size_ = 0;
  std::uint64_t appended_ = 0;   // Last sequence written.
  std::uint64_t durable_ = 0;    // Last sequence on disk.
  bool syncing_ = false;         // A leader is in fdatasync.
  bool sync_scheduled_ = false;  // Queued on (or running in) a sync thread.
  std::string failure_;          // Set once a write or sync failed.
  ErrorCode failure_code_ = ErrorCode::kIo;
  std::vector<std::pair<std::uint64_t, DurableCallback>> waiting_;
};

}  // namespace hbrb
