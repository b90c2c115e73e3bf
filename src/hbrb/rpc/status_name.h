// The names of gRPC status codes, as gRPC spells them: for messages, logs and
// metrics on both sides of a call.
#pragma once

#include <grpcpp/support/status.h>

namespace hbrb::proto {

// The number of gRPC status codes (0 to 16).
inline constexpr int kStatusCodes = 17;

// "OK", "NOT_FOUND", ...; "UNKNOWN" for a number outside the 17 codes.
inline const char* StatusCodeName(grpc::StatusCode code) {
  static constexpr const char* kNames[kStatusCodes] = {"OK",
                                                       "CANCELLED",
                                                       "UNKNOWN",
                                                       "INVALID_ARGUMENT",
                                                       "DEADLINE_EXCEEDED",
                                                       "NOT_FOUND",
                                                       "ALREADY_EXISTS",
                                                       "PERMISSION_DENIED",
                                                       "RESOURCE_EXHAUSTED",
                                                       "FAILED_PRECONDITION",
                                                       "ABORTED",
                                                       "OUT_OF_RANGE",
                                                       "UNIMPLEMENTED",
                                                       "INTERNAL",
                                                       "UNAVAILABLE",
                                                       "DATA_LOSS",
                                                       "UNAUTHENTICATED"};
  const int number = static_cast<int>(code);
  return number >= 0 && number < kStatusCodes ? kNames[number] : "UNKNOWN";
}

}  // namespace hbrb::proto
