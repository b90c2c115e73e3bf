// Whole-file reads, read-only mappings, and atomic, durable file writes.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "hbrb/util/aligned_buffer.h"

namespace hbrb {

// Reads a whole regular file into a 64-byte aligned buffer. Throws Error
// (kNotFound / kIo) naming the file.
AlignedBuffer ReadFileAligned(const std::string& path);
// Reads a whole file; throws Error (kNotFound / kIo) naming it.
std::vector<std::uint8_t> ReadFileBytes(const std::string& path);
// Who may read a written file: the server's own state (databases, logs, the
// active-vocabulary record) stays its owner's; files made for users
// (vocabularies, descriptor files) get the usual permissions (0666 less the
// umask, 0644 under the common umask 022), so that another account can serve
// them.
enum class FileAccess { kOwnerOnly, kUmask };

// Writes bytes to path atomically and durably (temporary file
// "<path>.tmp.<pid>.<n>", fsync, rename, fsync of the directory). Throws Error
// naming the file: kResourceExhausted when the disk is full, kIo otherwise.
void WriteFileAtomically(const std::string& path, const void* data, std::size_t size,
                         FileAccess access = FileAccess::kOwnerOnly);

// A file written in pieces and made visible whole: bytes go to the temporary
// "<path>.tmp.<pid>.<n>" (0600, or 0666 less the umask), Commit fsyncs it, renames it over `path`
// and fsyncs the directory. Destroyed without Commit (or after a failure), it removes the
// temporary: `path` is never half-written. Errors as WriteFileAtomically. Written bytes are handed
// to the disk (and waited for) every `write_back_bytes`, so that a large file never leaves a mass
// of dirty pages for the final fsync.
class AtomicFileWriter {
 public:
  explicit AtomicFileWriter(std::string path, std::uint64_t write_back_bytes = 1u << 20,
                            FileAccess access = FileAccess::kOwnerOnly);
  ~AtomicFileWriter();
  AtomicFileWriter(const AtomicFileWriter&) = delete;
  AtomicFileWriter& operator=(const AtomicFileWriter&) = delete;

  void Append(const void* data, std::size_t size);
  void Commit();
  std::uint64_t bytes_written() const { return written_; }
  const std::string& temporary_path() const { return temporary_; }

 private:
  void Fail(const char* what);

  const std::string path_;
  const std::uint64_t write_back_bytes_;
  std::string temporary_;
  int fd_ = -1;
  std::uint64_t written_ = 0;
  std::uint64_t written_back_ = 0;  // Bytes already handed to writeback.
};

// A whole regular file mapped read-only, for reading large files without
// copying them into memory (the pages are the page cache's, read as touched).
// Throws Error (kNotFound / kIo) naming the file. An empty file maps to
// data() == nullptr, size() == 0.
class MappedFile {
 public:
  explicit MappedFile(const std::string& path);
  ~MappedFile();
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;

  const std::uint8_t* data() const { return data_; }
  std::size_t size() const { return size_; }
  // Tells the kernel that the bytes before `offset` will not be read again.
  void DoneWith(std::size_t offset);

 private:
  const std::uint8_t* data_ = nullptr;
  std::size_t size_ = 0;
  std::size_t released_ = 0;
};

// fsyncs the directory holding `path` (to make a created, renamed or removed
// entry durable). Throws Error (kIo) naming it.
void SyncDirectoryOf(const std::string& path);

}  // namespace hbrb
