#include "hbrb/util/files.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <string>

#include "hbrb/util/error.h"

namespace hbrb {
AlignedBuffer ReadFileAligned(const std::string& path) {
  int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) ThrowSystemError("cannot open", path, errno);
  struct stat info {};
  if (::fstat(fd, &info) != 0) {
    int error_number = errno;
    ::close(fd);
    ThrowSystemError("cannot stat", path, error_number);
  }
  if (!S_ISREG(info.st_mode)) {
    ::close(fd);
    throw Error(ErrorCode::kIo, path + ": not a regular file");
  }
  AlignedBuffer buffer(static_cast<std::size_t>(info.st_size));
  std::size_t done = 0;
  while (done < buffer.size()) {
    ssize_t n = ::read(fd, buffer.data() + done, buffer.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      int error_number = errno;
      ::close(fd);
      ThrowSystemError("read failed", path, error_number);
    }
    if (n == 0) {
      ::close(fd);
      throw Error(ErrorCode::kIo, path + ": file shrank while being read");
    }
    done += static_cast<std::size_t>(n);
  }
  ::close(fd);
  return buffer;
}

std::vector<std::uint8_t> ReadFileBytes(const std::string& path) {
  AlignedBuffer file = ReadFileAligned(path);
  return std::vector<std::uint8_t>(file.data(), file.data() + file.size());
}

void SyncDirectoryOf(const std::string& path) {
  const std::size_t slash = path.find_last_of('/');
  const std::string directory = slash == std::string::npos ? "." : path.substr(0, slash + 1);
  const int directory_fd = ::open(directory.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (directory_fd < 0) ThrowSystemError("cannot open directory of", path, errno);
  const int synced = ::fsync(directory_fd);
  const int error_number = errno;
  ::close(directory_fd);
  if (synced != 0) ThrowSystemError("directory fsync failed for", path, error_number);
}

AtomicFileWriter::AtomicFileWriter(std::string path, std::uint64_t write_back_bytes,
                                   FileAccess access)
    : path_(std::move(path)), write_back_bytes_(std::max<std::uint64_t>(write_back_bytes, 1)) {
  static std::atomic<unsigned> counter{0};
  temporary_ =
      path_ + ".tmp." + std::to_string(::getpid()) + "." + std::to_string(counter.fetch_add(1));
  const mode_t mode = access == FileAccess::kOwnerOnly ? 0600 : 0666;  // Less the umask.
  fd_ = ::open(temporary_.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, mode);
  if (fd_ < 0) ThrowSystemError("cannot create", temporary_, errno);
}

AtomicFileWriter::~AtomicFileWriter() {
  if (fd_ >= 0) {
    ::close(fd_);
    ::unlink(temporary_.c_str());
  }
}

void AtomicFileWriter::Fail(const char* what) {
  const int error_number = errno;
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
  ::unlink(temporary_.c_str());
  ThrowSystemError(what, temporary_, error_number);
}

void AtomicFileWriter::Append(const void* data, std::size_t size) {
  if (fd_ < 0) throw Error(ErrorCode::kIo, temporary_ + ": write after a failure or commit");
  const auto* bytes = static_cast<const std::uint8_t*>(data);
  std::size_t done = 0;
  while (done < size) {
    const ssize_t n = ::write(fd_, bytes + done, size - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) Fail("write failed");
    done += static_cast<std::size_t>(n);
  }
  written_ += size;
  // Written back as it goes: a large file never leaves a mass of dirty pages
  // for the final fsync, which would hold up every other fsync of the disk
  // (other databases' acknowledgements) meanwhile.
  if (written_ - written_back_ >= write_back_bytes_) {
    ::sync_file_range(
        fd_, static_cast<off_t>(written_back_), static_cast<off_t>(written_ - written_back_),
        SYNC_FILE_RANGE_WAIT_BEFORE | SYNC_FILE_RANGE_WRITE | SYNC_FILE_RANGE_WAIT_AFTER);
    written_back_ = written_;
  }
}

void AtomicFileWriter::Commit() {
  if (fd_ < 0) throw Error(ErrorCode::kIo, temporary_ + ": commit after a failure or commit");
  if (::fsync(fd_) != 0) Fail("fsync failed");
  const int fd = fd_;
  fd_ = -1;
  if (::close(fd) != 0) {
    const int error_number = errno;
    ::unlink(temporary_.c_str());
    ThrowSystemError("close failed", temporary_, error_number);
  }
  if (::rename(temporary_.c_str(), path_.c_str()) != 0) {
    const int error_number = errno;
    ::unlink(temporary_.c_str());
    ThrowSystemError("cannot rename " + temporary_ + " to", path_, error_number);
  }
  // The rename is durable only once the directory entry is on disk.
  SyncDirectoryOf(path_);
}

void WriteFileAtomically(const std::string& path, const void* data, std::size_t size,
                         FileAccess access) {
  AtomicFileWriter writer(path, std::uint64_t{1} << 20, access);
  writer.Append(data, size);
  writer.Commit();
}

MappedFile::MappedFile(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) ThrowSystemError("cannot open", path, errno);
  struct stat info {};
  if (::fstat(fd, &info) != 0) {
    const int error_number = errno;
    ::close(fd);
    ThrowSystemError("cannot stat", path, error_number);
  }
  if (!S_ISREG(info.st_mode)) {
    ::close(fd);
    throw Error(ErrorCode::kIo, path + ": not a regular file");
  }
  size_ = static_cast<std::size_t>(info.st_size);
  if (size_ > 0) {
    void* mapped = ::mmap(nullptr, size_, PROT_READ, MAP_PRIVATE, fd, 0);
    if (mapped == MAP_FAILED) {
      const int error_number = errno;
      ::close(fd);
      ThrowSystemError("cannot map", path, error_number);
    }
    ::madvise(mapped, size_, MADV_SEQUENTIAL);
    data_ = static_cast<const std::uint8_t*>(mapped);
  }
  ::close(fd);  // The mapping stays valid.
}

MappedFile::~MappedFile() {
  if (data_ != nullptr) ::munmap(const_cast<std::uint8_t*>(data_), size_);
}

void MappedFile::DoneWith(std::size_t offset) {
  // Whole pages only, and only forward.
  const std::size_t page = static_cast<std::size_t>(::sysconf(_SC_PAGESIZE));
  const std::size_t end = std::min(offset, size_) / page * page;
  if (data_ == nullptr || end <= released_) return;
  ::madvise(const_cast<std::uint8_t*>(data_) + released_, end - released_, MADV_DONTNEED);
  released_ = end;
}

}  // namespace hbrb
