// An append-only log of checksummed records: the write-ahead log under the
// durable place databases.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <exception>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <thread>
#include <utility>
#include <vector>

#include "hbrb/util/error.h"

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

// Record framing, little-endian: u32 payload length, u32 CRC-32C over the
// length field and the payload, then the payload. A record is valid only
// whole; the first invalid one ends the log.
//
// Thread-safe. Append returns once the record is written to the file (in
// order); WaitDurable(sequence) returns once it is on disk under the policy;
// WhenDurable(sequence, done) calls `done` then, without blocking its caller.
class RecordLog {
 public:
  using ReplayFn = std::function<void(std::string_view payload)>;
  // Gets the sync failure, or nullptr once the record is durable.
  using DurableCallback = std::function<void(std::exception_ptr failure)>;

  // Opens or creates the log at `path`, replays every intact record through
  // `replay` in order, truncates a torn or corrupt tail (after copying it to
  // <path>.dropped-at-<offset>) and describes it in `report`. Throws Error
  // (kIo) naming the file when it cannot be opened, read or truncated.
  static std::unique_ptr<RecordLog> Open(const std::string& path, const RecordLogOptions& options,
                                         const ReplayFn& replay, RecoveryReport* report);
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
  // already is (always, under kEveryWrite and kNone), else from the log's
  // sync thread, which shares one fdatasync among every record waiting. `done`
  // must not block for long (it holds up the callbacks after it) nor destroy
  // the log.
  void WhenDurable(std::uint64_t sequence, DurableCallback done);
  // Append and WaitDurable.
  std::uint64_t AppendDurable(std::string_view payload);
  // Empties the log, durably (after a snapshot has made it redundant).
  void Reset();

  std::uint64_t size_bytes() const;
  const std::string& path() const { return path_; }

 private:
  RecordLog(std::string path, int fd, const RecordLogOptions& options, std::uint64_t size);
  void SyncLocked(std::unique_lock<std::mutex>& lock);
  void SyncThreadLoop();

  const std::string path_;
  const int fd_;
  const RecordLogOptions options_;
  mutable std::mutex mutex_;
  std::condition_variable synced_;
  std::uint64_t size_ = 0;
  std::uint64_t appended_ = 0;  // Last sequence written.
  std::uint64_t durable_ = 0;   // Last sequence on disk.
  bool syncing_ = false;        // A leader is in fdatasync.
  std::string failure_;         // Set once a write or sync failed.
  ErrorCode failure_code_ = ErrorCode::kIo;
  // WhenDurable callbacks waiting for a sync, and the thread that runs them
  // (started with the first).
  std::vector<std::pair<std::uint64_t, DurableCallback>> waiting_;
  std::condition_variable work_;
  std::thread sync_thread_;
  bool stopping_ = false;
};

}  // namespace hbrb
