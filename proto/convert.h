// Conversions between the hbrb.v1 messages and the library's types, and the
// one mapping between hbrb::Error and grpc::Status. Shared by server and client.
#pragma once

#include <grpcpp/support/status.h>

#include <cstddef>
#include <optional>
#include <string>

#include "hbrb/error.h"
#include "hbrb/io.h"
#include "hbrb/types.h"
#include "hbrb/v1/hbrb.pb.h"

namespace hbrb::proto {

// Number of descriptors in a packed N x 32 byte field; throws Error
// (kInvalidArgument) naming `field` when the length is not a multiple of 32.
std::size_t DescriptorCount(const std::string& bytes, const std::string& field);
inline const std::uint8_t* DescriptorData(const std::string& bytes) {
  return reinterpret_cast<const std::uint8_t*>(bytes.data());
}

void ToProto(const BowVector& bow, v1::BowVector* out);
void ToProto(const FeatureVector& fv, v1::FeatureVector* out);
// Validates (parallel arrays of equal length, strictly increasing word ids,
// finite values) and converts; throws Error (kInvalidArgument) naming `field`.
BowVector FromProto(const v1::BowVector& bow, const std::string& field);
FeatureVector FromProto(const v1::FeatureVector& fv);

v1::Scoring ToProto(ScoringType scoring);
v1::Weighting ToProto(WeightingType weighting);
v1::VocabularyFormat ToProto(VocabularyFormat format);
// UNSPECIFIED gives nullopt; a value outside the enum throws kInvalidArgument.
std::optional<ScoringType> FromProto(v1::Scoring scoring);
std::optional<WeightingType> FromProto(v1::Weighting weighting);
std::optional<VocabularyFormat> FromProto(v1::VocabularyFormat format);

// The one place library errors become gRPC status codes.
grpc::Status ToStatus(const Error& error);
// The reverse, for clients that report a failed call as a library error.
ErrorCode ErrorCodeFromStatus(grpc::StatusCode code);

}  // namespace hbrb::proto
