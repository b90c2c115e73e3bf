// Conversions between the hbrb.v1 messages and the library's types (those of
// hbrb/rpc/service_types.h included), and the one mapping between hbrb::Error
// and grpc::Status. Shared by server and client: nothing else converts.
#pragma once

#include <grpcpp/support/status.h>

#include <cstddef>
#include <optional>
#include <string>
#include <string_view>

#include "hbrb/core/types.h"
#include "hbrb/io/io.h"
#include "hbrb/loops/loop_detector.h"
#include "hbrb/place/place_index.h"
#include "hbrb/rpc/service_types.h"
#include "hbrb/util/error.h"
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

// Every field is set (the library's values, defaults included).
void ToProto(const LoopDetectorOptions& options, v1::LoopOptions* out);
// Unset fields take the library's defaults. Values are not range-checked
// here: the LoopDetector constructor rejects invalid ones, naming the field.
LoopDetectorOptions FromProto(const v1::LoopOptions& options);

void ToProto(const Frame& frame, v1::Frame* out);
// Throws Error (kInvalidArgument) naming `field` when the descriptors are not
// whole or the keypoints, if any, are not one per descriptor.
Frame FromProto(const v1::Frame& frame, const std::string& field);

v1::LoopStatus ToProto(LoopStatus status);
// Throws Error (kInvalidArgument) for UNSPECIFIED or a value outside the enum.
LoopStatus FromProto(v1::LoopStatus status);
void ToProto(const LoopResult& result, v1::DetectLoopResponse* out);
// Throws Error (kInvalidArgument) for a bad status or a fundamental matrix
// that is neither empty nor 9 values.
LoopResult FromProto(const v1::DetectLoopResponse& response);

// The API's names of the enum values (e.g. "SCORING_L1"), for display.
std::string ScoringName(ScoringType scoring);
std::string WeightingName(WeightingType weighting);
std::string JobStateName(JobState state);

void ToProto(const VocabularyInfo& info, v1::InfoResponse* out);
// Throws Error (kInvalidArgument) for an unspecified or unknown enum value.
VocabularyInfo FromProto(const v1::InfoResponse& info);

void ToProto(const DatabaseInfo& info, v1::DatabaseInfo* out);
DatabaseInfo FromProto(const v1::DatabaseInfo& info);
void ToProto(const UnavailableDatabase& database, v1::UnavailableDatabase* out);
UnavailableDatabase FromProto(const v1::UnavailableDatabase& database);

// The query settings of a request: max_results 0 means 10, max_id 0 no limit.
// A max_id of 0 therefore cannot be sent (ToProto would send "no limit"): the
// client answers such a query itself, as no id is below 0.
DatabaseQueryOptions QueryOptionsFromProto(const v1::QueryRequest& request);
void ToProto(const DatabaseQueryOptions& options, bool with_metadata, v1::QueryRequest* out);
void ToProto(const DatabaseQueryResult& hit, bool with_metadata, v1::QueryResult* out);
QueryHit FromProto(const v1::QueryResult& result);

// The bow vector, features (when present) and checksum of a response.
TransformResult FromProto(const v1::TransformResponse& response);

// Every field is sent as given; "not given" stays UNSPECIFIED (or 0).
void ToProto(const TrainingJobOptions& options, v1::TrainOptions* out);
// Validates (k 2..255, L 1..10, known enum values) and converts; throws
// Error (kInvalidArgument) naming the field.
TrainingJobOptions FromProto(const v1::TrainOptions& options);

v1::JobState ToProto(JobState state);
// Throws Error (kInvalidArgument) for UNSPECIFIED or a value outside the enum.
JobState FromProto(v1::JobState state);
void ToProto(const TrainingJob& job, v1::JobStatus* out);
TrainingJob FromProto(const v1::JobStatus& job);

// Client input as echoed in messages and logs: at most `max` characters,
// longer text cut with "... (N bytes)", so a huge name does not come back
// as a huge message.
std::string Abbreviate(std::string_view text, std::size_t max = 128);
// Largest status message ToStatus gives; longer ones are abbreviated.
inline constexpr std::size_t kMaxStatusMessage = 1024;

// The one place library errors become gRPC status codes. The message is cut
// to kMaxStatusMessage characters.
grpc::Status ToStatus(const Error& error);
// The reverse, for clients that report a failed call as a library error.
ErrorCode ErrorCodeFromStatus(grpc::StatusCode code);

}  // namespace hbrb::proto
