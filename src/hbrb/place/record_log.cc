#include "hbrb/place/record_log.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <vector>

#include "hbrb/io/io.h"
#include "hbrb/util/bytes.h"
#include "hbrb/util/crc32c.h"
#include "hbrb/util/error.h"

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

void WriteAll(int fd, const std::uint8_t* data, std::size_t size, const std::string& path) {
  while (size > 0) {
    const ssize_t n = ::write(fd, data, size);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) ThrowSystem("write failed", path, errno);
    data += n;
    size -= static_cast<std::size_t>(n);
  }
}

}  // namespace

std::unique_ptr<RecordLog> RecordLog::Open(const std::string& path, const RecordLogOptions& options,
                                           const ReplayFn& replay, RecoveryReport* report) {
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0600);
  if (fd < 0) ThrowSystem("cannot open log", path, errno);
  std::unique_ptr<RecordLog> log;
  try {
    struct stat info {};
    if (::fstat(fd, &info) != 0) ThrowSystem("cannot stat log", path, errno);
    const auto file_size = static_cast<std::uint64_t>(info.st_size);
    std::vector<std::uint8_t> bytes(file_size);
    std::size_t done = 0;
    while (done < bytes.size()) {
      const ssize_t n =
          ::pread(fd, bytes.data() + done, bytes.size() - done, static_cast<off_t>(done));
      if (n < 0 && errno == EINTR) continue;
      if (n < 0) ThrowSystem("read failed", path, errno);
      if (n == 0) break;
      done += static_cast<std::size_t>(n);
    }
    RecoveryReport found;
    std::uint64_t offset = 0;
    while (offset < done) {
      if (done - offset < kFrameBytes) {
        found.reason = "offset " + std::to_string(offset) + ": torn record header";
        break;
      }
      const auto length = LoadLittleEndian<std::uint32_t>(bytes.data() + offset);
      const auto crc = LoadLittleEndian<std::uint32_t>(bytes.data() + offset + 4);
      if (length > options.max_record_bytes || length > done - offset - kFrameBytes) {
        found.reason = "offset " + std::to_string(offset) + ": record of " +
                       std::to_string(length) + " bytes runs past the end (torn write)";
        break;
      }
      const std::uint8_t* payload = bytes.data() + offset + kFrameBytes;
      if (FrameCrc(length, payload) != crc) {
        found.reason = "offset " + std::to_string(offset) + ": record checksum mismatch";
        break;
      }
      replay(std::string_view(reinterpret_cast<const char*>(payload), length));
      ++found.records;
      offset += kFrameBytes + length;
    }
    found.valid_bytes = offset;
    found.dropped_bytes = file_size - offset;
    if (found.dropped_bytes > 0) {
      // Kept aside before the truncation: a tail torn by a crash was never
      // acknowledged, but one damaged on disk may have been.
      found.saved_tail_path = path + ".dropped-at-" + std::to_string(offset);
      WriteFileAtomically(found.saved_tail_path, bytes.data() + offset,
                          static_cast<std::size_t>(found.dropped_bytes));
      if (::ftruncate(fd, static_cast<off_t>(offset)) != 0)
        ThrowSystem("cannot truncate", path, errno);
      if (::fdatasync(fd) != 0) ThrowSystem("fdatasync failed", path, errno);
    }
    if (::lseek(fd, static_cast<off_t>(offset), SEEK_SET) < 0)
      ThrowSystem("seek failed", path, errno);
    log.reset(new RecordLog(path, fd, options, offset));
    log->appended_ = log->durable_ = found.records;
    if (report) *report = std::move(found);
  } catch (...) {
    if (!log) ::close(fd);
    throw;
  }
  return log;
}

RecordLog::RecordLog(std::string path, int fd, const RecordLogOptions& options, std::uint64_t size)
    : path_(std::move(path)), fd_(fd), options_(options), size_(size) {}

RecordLog::~RecordLog() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stopping_ = true;
  }
  work_.notify_all();
  if (sync_thread_.joinable()) sync_thread_.join();
  ::close(fd_);
}

void RecordLog::WhenDurable(std::uint64_t sequence, DurableCallback done) {
  std::unique_lock<std::mutex> lock(mutex_);
  if (durable_ >= sequence || !failure_.empty()) {
    std::exception_ptr failure;
    if (durable_ < sequence) failure = std::make_exception_ptr(Error(failure_code_, failure_));
    lock.unlock();
    done(failure);
    return;
  }
  waiting_.emplace_back(sequence, std::move(done));
  if (!sync_thread_.joinable()) sync_thread_ = std::thread([this] { SyncThreadLoop(); });
  lock.unlock();
  work_.notify_one();
}

void RecordLog::SyncThreadLoop() {
  std::unique_lock<std::mutex> lock(mutex_);
  while (true) {
    work_.wait(lock, [this] { return stopping_ || !waiting_.empty(); });
    if (waiting_.empty()) return;  // Stopping, nothing left to report.
    std::uint64_t needed = 0;
    for (const auto& [sequence, done] : waiting_) needed = std::max(needed, sequence);
    if (durable_ < needed && failure_.empty()) {
      if (syncing_) {
        synced_.wait(lock);  // A WaitDurable caller is syncing: its sync may cover these.
      } else {
        try {
          SyncLocked(lock);
        } catch (const Error&) {
          // Recorded in failure_: the waiters below get it.
        }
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
    lock.unlock();
    for (auto& [sequence, done] : ready) done(sequence <= durable ? nullptr : failure);
    lock.lock();
  }
}

std::uint64_t RecordLog::Append(std::string_view payload) {
  if (payload.size() > options_.max_record_bytes) {
    throw Error(ErrorCode::kResourceExhausted,
                path_ + ": record of " + std::to_string(payload.size()) + " bytes exceeds the " +
                    std::to_string(options_.max_record_bytes) + "-byte limit");
  }
  const auto length = static_cast<std::uint32_t>(payload.size());
  ByteWriter frame_writer(kFrameBytes + payload.size());
  frame_writer.U32(length);
  frame_writer.U32(FrameCrc(length, payload.data()));
  frame_writer.Bytes(payload.data(), payload.size());
  const std::vector<std::uint8_t> frame = frame_writer.Take();
  std::unique_lock<std::mutex> lock(mutex_);
  if (!failure_.empty()) throw Error(failure_code_, failure_);
  try {
    WriteAll(fd_, frame.data(), frame.size(), path_);
  } catch (const Error& e) {
    // A partial frame may be on disk; cut it off so the file stays a valid log.
    if (::ftruncate(fd_, static_cast<off_t>(size_)) != 0 ||
        ::lseek(fd_, static_cast<off_t>(size_), SEEK_SET) < 0) {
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
  // this one fdatasync; appenders arriving meanwhile wait for the next.
  syncing_ = true;
  const std::uint64_t target = appended_;
  lock.unlock();
  const int result = ::fdatasync(fd_);
  const int error_number = errno;
  lock.lock();
  syncing_ = false;
  if (result != 0) {
    failure_ = path_ + ": fdatasync failed: " + std::strerror(error_number);
    failure_code_ = error_number == ENOSPC ? ErrorCode::kResourceExhausted : ErrorCode::kIo;
  } else if (target > durable_) {
    durable_ = target;
  }
  synced_.notify_all();
  if (!failure_.empty()) throw Error(failure_code_, failure_);
}

void RecordLog::WaitDurable(std::uint64_t sequence) {
  std::unique_lock<std::mutex> lock(mutex_);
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

void RecordLog::Reset() {
  std::unique_lock<std::mutex> lock(mutex_);
  if (::ftruncate(fd_, 0) != 0) ThrowSystem("cannot truncate", path_, errno);
  if (::lseek(fd_, 0, SEEK_SET) < 0) ThrowSystem("seek failed", path_, errno);
  if (::fdatasync(fd_) != 0) ThrowSystem("fdatasync failed", path_, errno);
  size_ = 0;
  durable_ = appended_;
  work_.notify_all();  // Waiting callbacks are satisfied: the data is in the snapshot.
}

std::uint64_t RecordLog::size_bytes() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return size_;
}

}  // namespace hbrb
