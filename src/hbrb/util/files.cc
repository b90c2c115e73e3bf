#include "hbrb/util/files.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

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

void WriteFileAtomically(const std::string& path, const void* data, std::size_t size) {
  static std::atomic<unsigned> counter{0};
  std::string temporary =
      path + ".tmp." + std::to_string(::getpid()) + "." + std::to_string(counter.fetch_add(1));
  int fd = ::open(temporary.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0600);
  if (fd < 0) ThrowSystemError("cannot create", temporary, errno);
  auto fail = [&](const char* what) {
    int error_number = errno;
    ::close(fd);
    ::unlink(temporary.c_str());
    ThrowSystemError(what, temporary, error_number);
  };
  const auto* bytes = static_cast<const std::uint8_t*>(data);
  std::size_t done = 0;
  while (done < size) {
    ssize_t n = ::write(fd, bytes + done, size - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) fail("write failed");
    done += static_cast<std::size_t>(n);
  }
  if (::fsync(fd) != 0) fail("fsync failed");
  if (::close(fd) != 0) {
    int error_number = errno;
    ::unlink(temporary.c_str());
    ThrowSystemError("close failed", temporary, error_number);
  }
  if (::rename(temporary.c_str(), path.c_str()) != 0) {
    int error_number = errno;
    ::unlink(temporary.c_str());
    ThrowSystemError("cannot rename " + temporary + " to", path, error_number);
  }
  // The rename is durable only once the directory entry is on disk.
  const std::size_t slash = path.find_last_of('/');
  const std::string directory = slash == std::string::npos ? "." : path.substr(0, slash + 1);
  const int directory_fd = ::open(directory.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (directory_fd < 0) ThrowSystemError("cannot open directory of", path, errno);
  const int synced = ::fsync(directory_fd);
  const int error_number = errno;
  ::close(directory_fd);
  if (synced != 0) ThrowSystemError("directory fsync failed for", path, error_number);
}

}  // namespace hbrb
