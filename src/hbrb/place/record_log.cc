#include "hbrb/place/record_log.h"

#include <fcntl.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <vector>

#include "hbrb/util/bytes.h"
#include "hbrb/util/crc32c.h"
#include "hbrb/util/error.h"
#include "hbrb/util/files.h"

namespace hbrb {

namespace {

constexpr std::size_t kFrameBytes = 8;

[[noreturn]] void ThrowSystem(const std::string& what, const std::string& path, int error_number) {
  throw Error(error_number == ENOSPC ? ErrorCode::kResourceExhausted : ErrorCode::kIo,
              path + ": " + what + ": " + std::strerror(error_number));
}

std::uint32_t FrameCrc(std::uint32_t length, const void* payload) {
  std::uint32_t crc = Crc32c(&length, 4);
  return Crc32c(payload, length, crc);
}

void WriteAllAt(int fd, const std::uint8_t* data, std::size_t size, std::uint64_t offset,
                const std::string& path) {
  while (size > 0) {
    const ssize_t n = ::pwrite(fd, data, size, static_cast<off_t>(offset));
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) ThrowSystem("write failed", path, errno);
    data += n;
    size -= static_cast<std::size_t>(n);
    offset += static_cast<std::uint64_t>(n);
  }
}

int OpenLogFile(const std::string& path, bool* created) {
  int fd = ::open(path.c_str(), O_RDWR | O_CLOEXEC);
  if (fd < 0 && errno == ENOENT) {
    fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0600);
    if (created) *created = fd >= 0;
  }
  if (fd < 0) ThrowSystem("cannot open log", path, errno);
  return fd;
}

}  // namespace

void LogResourcesOptions::Check() const {
  if (sync_threads < 1 || sync_threads > 64) {
    throw Error(ErrorCode::kInvalidArgument,
                "log sync threads " + std::to_string(sync_threads) + " out of range 1..64");
  }
  if (max_open_files > (1u << 20)) {
    throw Error(
        ErrorCode::kInvalidArgument,
        "log max open files " + std::to_string(max_open_files) + " out of range 0..1048576");
  }
}

namespace {

LogResourcesOptions Resolved(LogResourcesOptions options) {
  options.Check();
  if (options.max_open_files == 0) {
    struct rlimit limit {};
    std::size_t descriptors = 1024;
    if (::getrlimit(RLIMIT_NOFILE, &limit) == 0 && limit.rlim_cur != RLIM_INFINITY) {
      descriptors = static_cast<std::size_t>(limit.rlim_cur);
    }
    options.max_open_files = std::clamp<std::size_t>(descriptors / 4, 16, 1024);
  }
  return options;
}

}  // namespace

LogResources::LogResources(const LogResourcesOptions& options) : options_(Resolved(options)) {
  try {
    for (int i = 0; i < options_.sync_threads; ++i) {
      sync_threads_.emplace_back([this] { SyncLoop(); });
    }
  } catch (...) {
    {
      std::lock_guard lock(sync_mutex_);
      stopping_ = true;
    }
    sync_work_.notify_all();
    for (std::thread& thread : sync_threads_) thread.join();
    throw;
  }
}

LogResources::~LogResources() {
  {
    std::lock_guard lock(sync_mutex_);
    stopping_ = true;
  }
  sync_work_.notify_all();
  for (std::thread& thread : sync_threads_) thread.join();
}

std::shared_ptr<LogResources> LogResources::Default() {
  static const std::shared_ptr<LogResources> resources = std::make_shared<LogResources>();
  return resources;
}

std::size_t LogResources::open_files() const {
  std::lock_guard lock(files_mutex_);
  return open_.size();
}

std::uint64_t LogResources::sync_rounds() const {
  std::lock_guard lock(sync_mutex_);
  return sync_rounds_;
}

void LogResources::WaitForPendingSyncs(std::chrono::milliseconds max_wait) {
  std::unique_lock lock(flight_mutex_);
  std::size_t queued = 0;
  {
    std::lock_guard queue_lock(sync_mutex_);
    queued = sync_queue_.size();
  }
  if (syncs_in_flight_ == 0 && queued == 0) return;
  // A queued round may need no fdatasync of its own (another covered it):
  // only one landing is awaited for the queue.
  const std::uint64_t target =
      syncs_landed_ + std::max<std::uint64_t>(syncs_in_flight_, queued > 0 ? 1 : 0);
  flight_done_.wait_for(lock, max_wait, [&] { return syncs_landed_ >= target; });
}

void LogResources::ScheduleSync(std::shared_ptr<RecordLog> log) {
  {
    std::lock_guard lock(sync_mutex_);
    sync_queue_.push_back(std::move(log));
  }
  sync_work_.notify_one();
}

void LogResources::SyncLoop() {
  std::unique_lock lock(sync_mutex_);
  while (true) {
    // Queued logs are synced even when stopping: their callbacks are owed.
    sync_work_.wait(lock, [this] { return stopping_ || !sync_queue_.empty(); });
    if (sync_queue_.empty()) return;
    std::shared_ptr<RecordLog> log = std::move(sync_queue_.front());
    sync_queue_.pop_front();
    ++sync_rounds_;
    lock.unlock();
    const bool again = log->RunSyncRound();
    if (again) {
      ScheduleSync(log);
    } else {
      Trim();
    }
    log.reset();  // May destroy the log: outside every lock.
    lock.lock();
  }
}

void LogResources::NoteOpened(RecordLog* log) {
  std::lock_guard lock(files_mutex_);
  open_.push_front(log);
  log->lru_ = open_.begin();
  TrimLocked(log);
}

void LogResources::NoteUsed(RecordLog* log) {
  std::lock_guard lock(files_mutex_);
  if (log->lru_ != open_.begin()) open_.splice(open_.begin(), open_, log->lru_);
}

void LogResources::Forget(RecordLog* log) {
  // Under files_mutex_, as every close by TrimLocked.
  std::lock_guard lock(files_mutex_);
  if (log->fd_ < 0) return;
  open_.erase(log->lru_);
  ::close(log->fd_);
  log->fd_ = -1;
}

void LogResources::Trim() {
  std::lock_guard lock(files_mutex_);
  TrimLocked(nullptr);
}

void LogResources::TrimLocked(RecordLog* keep) {
  // The victim's own lock is only tried: a log appending (holding its lock)
  // may be waiting for files_mutex_ right now.
  auto it = open_.end();
  while (open_.size() > options_.max_open_files && it != open_.begin()) {
    --it;
    RecordLog* victim = *it;
    if (victim == keep || !victim->TryCloseIdle()) continue;
    it = open_.erase(it);
  }
}

std::shared_ptr<RecordLog> RecordLog::Open(const std::string& path, const RecordLogOptions& options,
                                           const ReplayFn& replay, RecoveryReport* report,
                                           std::shared_ptr<LogResources> resources) {
  if (!resources) resources = LogResources::Default();
  bool created = false;
  const int fd = OpenLogFile(path, &created);
  std::shared_ptr<RecordLog> log;
  try {
    if (created) SyncDirectoryOf(path);
    RecoveryReport found;
    std::uint64_t file_size = 0;
    std::uint64_t offset = 0;
    struct stat info {};
    if (::fstat(fd, &info) != 0) ThrowSystem("cannot stat log", path, errno);
    if (info.st_size > 0) {
      MappedFile file(path);
      const std::uint8_t* bytes = file.data();
      const std::size_t size = file.size();
      file_size = size;
      while (offset < size) {
        if (size - offset < kFrameBytes) {
          found.reason = "offset " + std::to_string(offset) + ": torn record header";
          break;
        }
        const auto length = LoadLittleEndian<std::uint32_t>(bytes + offset);
        const auto crc = LoadLittleEndian<std::uint32_t>(bytes + offset + 4);
        if (length > options.max_record_bytes || length > size - offset - kFrameBytes) {
          found.reason = "offset " + std::to_string(offset) + ": record of " +
                         std::to_string(length) + " bytes runs past the end (torn write)";
          break;
        }
        const std::uint8_t* payload = bytes + offset + kFrameBytes;
        if (FrameCrc(length, payload) != crc) {
          found.reason = "offset " + std::to_string(offset) + ": record checksum mismatch";
          break;
        }
        replay(std::string_view(reinterpret_cast<const char*>(payload), length));
        ++found.records;
        offset += kFrameBytes + length;
        file.DoneWith(offset);
      }
      found.valid_bytes = offset;
      found.dropped_bytes = file_size - offset;
      if (found.dropped_bytes > 0) {
        // Kept aside before the truncation: a tail torn by a crash was never
        // acknowledged, but one damaged on disk may have been.
        found.saved_tail_path = path + ".dropped-at-" + std::to_string(offset);
        WriteFileAtomically(found.saved_tail_path, bytes + offset,
                            static_cast<std::size_t>(found.dropped_bytes));
      }
    }
    if (found.dropped_bytes > 0) {
      if (::ftruncate(fd, static_cast<off_t>(offset)) != 0)
        ThrowSystem("cannot truncate", path, errno);
      if (::fdatasync(fd) != 0) ThrowSystem("fdatasync failed", path, errno);
    }
    log.reset(new RecordLog(path, options, offset, resources));
    log->appended_ = log->durable_ = found.records;
    log->fd_ = fd;
    resources->NoteOpened(log.get());
    if (report) *report = std::move(found);
  } catch (...) {
    if (!log) ::close(fd);
    throw;
  }
  return log;
}

RecordLog::RecordLog(std::string path, const RecordLogOptions& options, std::uint64_t size,
                     std::shared_ptr<LogResources> resources)
    : path_(std::move(path)), options_(options), resources_(std::move(resources)), size_(size) {}

RecordLog::~RecordLog() {
  // No sync round can be running or queued: it would hold a reference.
  resources_->Forget(this);
}

void RecordLog::EnsureOpenLocked() {
  if (fd_ >= 0) {
    resources_->NoteUsed(this);
    return;
  }
  fd_ = OpenLogFile(path_, nullptr);
  resources_->NoteOpened(this);
}

bool RecordLog::TryCloseIdle() {
  std::unique_lock lock(mutex_, std::try_to_lock);
  if (!lock.owns_lock()) return false;
  if (fd_ < 0 || durable_ < appended_ || !waiting_.empty() || syncing_ || sync_scheduled_) {
    return false;
  }
  ::close(fd_);
  fd_ = -1;
  return true;
}

void RecordLog::WhenDurable(std::uint64_t sequence, DurableCallback done) {
  std::unique_lock lock(mutex_);
  if (durable_ >= sequence || !failure_.empty()) {
    std::exception_ptr failure;
    if (durable_ < sequence) failure = std::make_exception_ptr(Error(failure_code_, failure_));
    lock.unlock();
    done(failure);
    return;
  }
  waiting_.emplace_back(sequence, std::move(done));
  if (sync_scheduled_) return;
  sync_scheduled_ = true;
  lock.unlock();
  resources_->ScheduleSync(shared_from_this());
}

bool RecordLog::RunSyncRound() {
  std::unique_lock lock(mutex_);
  std::uint64_t needed = 0;
  for (const auto& [sequence, done] : waiting_) needed = std::max(needed, sequence);
  while (durable_ < needed && failure_.empty()) {
    if (syncing_) {
      synced_.wait(lock);  // A WaitDurable caller is syncing: its sync may cover these.
      continue;
    }
    try {
      SyncLocked(lock);
    } catch (const Error&) {
      // Recorded in failure_: the waiters below get it.
    }
  }
  // Everything durable now, or everything when the log has failed.
  std::vector<std::pair<std::uint64_t, DurableCallback>> ready;
  std::vector<std::pair<std::uint64_t, DurableCallback>> still_waiting;
  for (auto& waiter : waiting_) {
    (waiter.first <= durable_ || !failure_.empty() ? ready : still_waiting)
        .push_back(std::move(waiter));
  }
  waiting_ = std::move(still_waiting);
  const std::exception_ptr failure =
      failure_.empty() ? nullptr : std::make_exception_ptr(Error(failure_code_, failure_));
  const std::uint64_t durable = durable_;
  const bool again = !waiting_.empty();
  if (!again) sync_scheduled_ = false;
  lock.unlock();
  for (auto& [sequence, done] : ready) done(sequence <= durable ? nullptr : failure);
  return again;
}

std::uint64_t RecordLog::Append(std::string_view payload) {
  if (payload.size() > options_.max_record_bytes) {
    throw Error(ErrorCode::kResourceExhausted,
                path() + ": record of " + std::to_string(payload.size()) + " bytes exceeds the " +
                    std::to_string(options_.max_record_bytes) + "-byte limit");
  }
  const auto length = static_cast<std::uint32_t>(payload.size());
  ByteWriter frame_writer(kFrameBytes + payload.size());
  frame_writer.U32(length);
  frame_writer.U32(FrameCrc(length, payload.data()));
  frame_writer.Bytes(payload.data(), payload.size());
  const std::vector<std::uint8_t> frame = frame_writer.Take();
  std::unique_lock lock(mutex_);
  if (!failure_.empty()) throw Error(failure_code_, failure_);
  EnsureOpenLocked();
  try {
    WriteAllAt(fd_, frame.data(), frame.size(), size_, path_);
  } catch (const Error& e) {
    // A partial frame may be on disk; cut it off so the file stays a valid log.
    if (::ftruncate(fd_, static_cast<off_t>(size_)) != 0) {
      failure_ = e.what();
      failure_code_ = e.code();
    }
    throw;
  }
  size_ += frame.size();
  const std::uint64_t sequence = ++appended_;
  if (options_.sync == SyncPolicy::kEveryWrite) SyncLocked(lock);
  if (options_.sync == SyncPolicy::kNone) durable_ = appended_;
  return sequence;
}

void RecordLog::SyncLocked(std::unique_lock<std::mutex>& lock) {
  // The caller becomes the leader: everything written so far is covered by
  // this one fdatasync; appenders arriving meanwhile wait for the next. The
  // file is open: it is only closed once every record is durable.
  syncing_ = true;
  const std::uint64_t target = appended_;
  const int fd = fd_;
  lock.unlock();
  {
    std::lock_guard flight(resources_->flight_mutex_);
    ++resources_->syncs_in_flight_;
  }
  const auto sync_start = std::chrono::steady_clock::now();
  const int result = ::fdatasync(fd);
  const int error_number = errno;
  {
    std::lock_guard flight(resources_->flight_mutex_);
    --resources_->syncs_in_flight_;
    ++resources_->syncs_landed_;
  }
  resources_->flight_done_.notify_all();
  const auto sync_nanos = std::chrono::duration_cast<std::chrono::nanoseconds>(
                              std::chrono::steady_clock::now() - sync_start)
                              .count();
  lock.lock();
  syncing_ = false;
  if (result != 0) {
    failure_ = path_ + ": fdatasync failed: " + std::strerror(error_number);
    failure_code_ = error_number == ENOSPC ? ErrorCode::kResourceExhausted : ErrorCode::kIo;
  } else {
    resources_->sync_seconds_.Record(static_cast<double>(sync_nanos) * 1e-9);
    const std::uint64_t batch = target > durable_ ? target - durable_ : 0;
    resources_->sync_batch_.Record(static_cast<double>(batch));
    if (batch > 0) durable_ = target;
  }
  synced_.notify_all();
  if (!failure_.empty()) throw Error(failure_code_, failure_);
}

void RecordLog::WaitDurable(std::uint64_t sequence) {
  std::unique_lock lock(mutex_);
  while (durable_ < sequence) {
    if (!failure_.empty()) throw Error(failure_code_, failure_);
    if (syncing_) {
      synced_.wait(lock);
    } else {
      SyncLocked(lock);
    }
  }
}

std::uint64_t RecordLog::AppendDurable(std::string_view payload) {
  const std::uint64_t sequence = Append(payload);
  WaitDurable(sequence);
  return sequence;
}

void RecordLog::Flush() { WaitDurable(last_sequence()); }

void RecordLog::RenameTo(const std::string& path) {
  std::lock_guard lock(mutex_);
  if (::rename(path_.c_str(), path.c_str()) != 0) {
    ThrowSystem("cannot rename to " + path, path_, errno);
  }
  path_ = path;
  SyncDirectoryOf(path_);
}

std::uint64_t RecordLog::size_bytes() const {
  std::lock_guard lock(mutex_);
  return size_;
}

std::uint64_t RecordLog::last_sequence() const {
  std::lock_guard lock(mutex_);
  return appended_;
}

std::string RecordLog::path() const {
  std::lock_guard lock(mutex_);
  return path_;
}

bool RecordLog::is_open() const {
  std::lock_guard lock(mutex_);
  return fd_ >= 0;
}

}  // namespace hbrb
