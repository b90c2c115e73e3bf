// The one error type of the hbrb library.
#pragma once

#include <stdexcept>
#include <string>

namespace hbrb {

// What went wrong, coarse enough for a caller (the gRPC layer, a CLI) to pick a
// status code or an exit code without parsing the message.
enum class ErrorCode {
  kInvalidArgument,     // A caller passed a value that can never be valid.
  kNotFound,            // A named thing (file, database, job) does not exist.
  kAlreadyExists,       // A named thing exists and may not be created again.
  kCorrupt,             // A file or stream is malformed, truncated or fails its checksum.
  kUnsupported,         // Valid input that this build cannot handle (e.g. compressed .dbow3).
  kIo,                  // The operating system refused a read or a write.
  kResourceExhausted,   // A size or memory limit was exceeded.
  kCancelled,           // The operation was cancelled by its owner.
  kFailedPrecondition,  // The system is not in a state where the call can run.
  kDataLoss,            // Data kept by the system (e.g. a database snapshot) is damaged.
  kInternal,            // A bug: an invariant of the library does not hold.
};

// Returns a short lowercase name such as "corrupt" for messages and logs.
const char* ErrorCodeName(ErrorCode code);

// Every failure in the library is reported by throwing hbrb::Error. The message
// names the file, offset, line or field concerned so that it can be shown to a
// user as it is.
class Error : public std::runtime_error {
 public:
  Error(ErrorCode code, const std::string& message) : std::runtime_error(message), code_(code) {}

  ErrorCode code() const { return code_; }

 private:
  ErrorCode code_;
};

// Throws Error for a failed system call on `path` with errno `error_number`:
// kNotFound for ENOENT, kResourceExhausted for a full disk or quota (ENOSPC,
// EDQUOT), kIo otherwise; the message is "<path>: <what>: <strerror>".
[[noreturn]] void ThrowSystemError(const std::string& what, const std::string& path,
                                   int error_number);

}  // namespace hbrb
