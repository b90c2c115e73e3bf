#include "hbrb/util/error.h"

#include <cerrno>
#include <cstring>

#include "hbrb/util/bytes.h"

namespace hbrb {

const char* ErrorCodeName(ErrorCode code) {
  switch (code) {
    case ErrorCode::kInvalidArgument:
      return "invalid argument";
    case ErrorCode::kNotFound:
      return "not found";
    case ErrorCode::kAlreadyExists:
      return "already exists";
    case ErrorCode::kCorrupt:
      return "corrupt";
    case ErrorCode::kUnsupported:
      return "unsupported";
    case ErrorCode::kIo:
      return "i/o error";
    case ErrorCode::kResourceExhausted:
      return "resource exhausted";
    case ErrorCode::kCancelled:
      return "cancelled";
    case ErrorCode::kFailedPrecondition:
      return "failed precondition";
    case ErrorCode::kDataLoss:
      return "data loss";
    case ErrorCode::kInternal:
      return "internal";
  }
  return "unknown";
}

[[noreturn]] void ThrowSystemError(const std::string& what, const std::string& path,
                                   int error_number) {
  ErrorCode code = error_number == ENOENT ? ErrorCode::kNotFound : ErrorCode::kIo;
  if (error_number == ENOSPC || error_number == EDQUOT) code = ErrorCode::kResourceExhausted;
  throw Error(code, path + ": " + what + ": " + std::strerror(error_number));
}

void ThrowCorruptAt(const std::string& source, std::size_t offset, const std::string& what) {
  throw Error(ErrorCode::kCorrupt, source + ": offset " + std::to_string(offset) + ": " + what);
}

}  // namespace hbrb
