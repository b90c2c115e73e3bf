#include "convert.h"

#include <cmath>

namespace hbrb::proto {

std::size_t DescriptorCount(const std::string& bytes, const std::string& field) {
  if (bytes.size() % kDescriptorBytes != 0) {
    throw Error(ErrorCode::kInvalidArgument,
                field + ": " + std::to_string(bytes.size()) +
                    " bytes is not a whole number of 32-byte descriptors");
  }
  return bytes.size() / kDescriptorBytes;
}

void ToProto(const BowVector& bow, v1::BowVector* out) {
  out->clear_words();
  out->clear_values();
  out->mutable_words()->Reserve(static_cast<int>(bow.size()));
  out->mutable_values()->Reserve(static_cast<int>(bow.size()));
  for (const BowEntry& entry : bow) {
    out->add_words(entry.word);
    out->add_values(entry.value);
  }
}

void ToProto(const FeatureVector& fv, v1::FeatureVector* out) {
  out->clear_nodes();
  out->mutable_nodes()->Reserve(static_cast<int>(fv.size()));
  for (const FeatureNode& node : fv) {
    v1::FeatureNode* proto_node = out->add_nodes();
    proto_node->set_node(node.node);
    proto_node->mutable_features()->Add(node.features.begin(), node.features.end());
  }
}

BowVector FromProto(const v1::BowVector& bow, const std::string& field) {
  if (bow.words_size() != bow.values_size()) {
    throw Error(ErrorCode::kInvalidArgument, field + ": " + std::to_string(bow.words_size()) +
                                                 " words but " + std::to_string(bow.values_size()) +
                                                 " values");
  }
  BowVector result(static_cast<std::size_t>(bow.words_size()));
  for (int i = 0; i < bow.words_size(); ++i) {
    if (i > 0 && bow.words(i) <= bow.words(i - 1)) {
      throw Error(ErrorCode::kInvalidArgument, field + ".words[" + std::to_string(i) +
                                                   "]: word ids must be strictly increasing");
    }
    if (!std::isfinite(bow.values(i))) {
      throw Error(ErrorCode::kInvalidArgument,
                  field + ".values[" + std::to_string(i) + "]: not a finite number");
    }
    result[static_cast<std::size_t>(i)] = BowEntry{bow.words(i), bow.values(i)};
  }
  return result;
}

FeatureVector FromProto(const v1::FeatureVector& fv) {
  FeatureVector result;
  result.reserve(static_cast<std::size_t>(fv.nodes_size()));
  for (const v1::FeatureNode& node : fv.nodes()) {
    result.push_back(FeatureNode{node.node(), {node.features().begin(), node.features().end()}});
  }
  return result;
}

v1::Scoring ToProto(ScoringType scoring) {
  return static_cast<v1::Scoring>(static_cast<int>(scoring) + 1);
}

v1::Weighting ToProto(WeightingType weighting) {
  return static_cast<v1::Weighting>(static_cast<int>(weighting) + 1);
}

v1::VocabularyFormat ToProto(VocabularyFormat format) {
  switch (format) {
    case VocabularyFormat::kNative:
      return v1::VOCABULARY_FORMAT_NATIVE;
    case VocabularyFormat::kOrbSlamText:
      return v1::VOCABULARY_FORMAT_ORBSLAM_TEXT;
    case VocabularyFormat::kOrbSlamBinary:
      return v1::VOCABULARY_FORMAT_ORBSLAM_BINARY;
    case VocabularyFormat::kYaml:
      return v1::VOCABULARY_FORMAT_YAML;
    case VocabularyFormat::kFbow:
      return v1::VOCABULARY_FORMAT_FBOW;
    case VocabularyFormat::kDbow3:
      return v1::VOCABULARY_FORMAT_DBOW3;
  }
  return v1::VOCABULARY_FORMAT_UNSPECIFIED;
}

std::optional<ScoringType> FromProto(v1::Scoring scoring) {
  if (scoring == v1::SCORING_UNSPECIFIED) return std::nullopt;
  if (!v1::Scoring_IsValid(scoring)) {
    throw Error(ErrorCode::kInvalidArgument,
                "scoring: unknown value " + std::to_string(static_cast<int>(scoring)));
  }
  return static_cast<ScoringType>(static_cast<int>(scoring) - 1);
}

std::optional<WeightingType> FromProto(v1::Weighting weighting) {
  if (weighting == v1::WEIGHTING_UNSPECIFIED) return std::nullopt;
  if (!v1::Weighting_IsValid(weighting)) {
    throw Error(ErrorCode::kInvalidArgument,
                "weighting: unknown value " + std::to_string(static_cast<int>(weighting)));
  }
  return static_cast<WeightingType>(static_cast<int>(weighting) - 1);
}

std::optional<VocabularyFormat> FromProto(v1::VocabularyFormat format) {
  switch (format) {
    case v1::VOCABULARY_FORMAT_UNSPECIFIED:
      return std::nullopt;
    case v1::VOCABULARY_FORMAT_NATIVE:
      return VocabularyFormat::kNative;
    case v1::VOCABULARY_FORMAT_ORBSLAM_TEXT:
      return VocabularyFormat::kOrbSlamText;
    case v1::VOCABULARY_FORMAT_ORBSLAM_BINARY:
      return VocabularyFormat::kOrbSlamBinary;
    case v1::VOCABULARY_FORMAT_YAML:
      return VocabularyFormat::kYaml;
    case v1::VOCABULARY_FORMAT_FBOW:
      return VocabularyFormat::kFbow;
    case v1::VOCABULARY_FORMAT_DBOW3:
      return VocabularyFormat::kDbow3;
    default:
      break;
  }
  throw Error(ErrorCode::kInvalidArgument,
              "format: unknown value " + std::to_string(static_cast<int>(format)));
}

grpc::Status ToStatus(const Error& error) {
  grpc::StatusCode code = grpc::StatusCode::INTERNAL;
  switch (error.code()) {
    case ErrorCode::kInvalidArgument:
      code = grpc::StatusCode::INVALID_ARGUMENT;
      break;
    case ErrorCode::kNotFound:
      code = grpc::StatusCode::NOT_FOUND;
      break;
    case ErrorCode::kAlreadyExists:
      code = grpc::StatusCode::ALREADY_EXISTS;
      break;
    case ErrorCode::kCorrupt:
      code = grpc::StatusCode::INVALID_ARGUMENT;
      break;
    case ErrorCode::kUnsupported:
      code = grpc::StatusCode::UNIMPLEMENTED;
      break;
    case ErrorCode::kIo:
      code = grpc::StatusCode::UNAVAILABLE;
      break;
    case ErrorCode::kResourceExhausted:
      code = grpc::StatusCode::RESOURCE_EXHAUSTED;
      break;
    case ErrorCode::kCancelled:
      code = grpc::StatusCode::CANCELLED;
      break;
    case ErrorCode::kFailedPrecondition:
      code = grpc::StatusCode::FAILED_PRECONDITION;
      break;
    case ErrorCode::kDataLoss:
      code = grpc::StatusCode::DATA_LOSS;
      break;
    case ErrorCode::kInternal:
      code = grpc::StatusCode::INTERNAL;
      break;
  }
  return grpc::Status(code, error.what());
}

ErrorCode ErrorCodeFromStatus(grpc::StatusCode code) {
  switch (code) {
    case grpc::StatusCode::INVALID_ARGUMENT:
    case grpc::StatusCode::OUT_OF_RANGE:
      return ErrorCode::kInvalidArgument;
    case grpc::StatusCode::NOT_FOUND:
      return ErrorCode::kNotFound;
    case grpc::StatusCode::ALREADY_EXISTS:
      return ErrorCode::kAlreadyExists;
    case grpc::StatusCode::UNIMPLEMENTED:
      return ErrorCode::kUnsupported;
    case grpc::StatusCode::UNAVAILABLE:
    case grpc::StatusCode::DEADLINE_EXCEEDED:
      return ErrorCode::kIo;
    case grpc::StatusCode::RESOURCE_EXHAUSTED:
      return ErrorCode::kResourceExhausted;
    case grpc::StatusCode::CANCELLED:
      return ErrorCode::kCancelled;
    case grpc::StatusCode::FAILED_PRECONDITION:
    case grpc::StatusCode::PERMISSION_DENIED:
    case grpc::StatusCode::UNAUTHENTICATED:
      return ErrorCode::kFailedPrecondition;
    case grpc::StatusCode::DATA_LOSS:
      return ErrorCode::kDataLoss;
    default:
      return ErrorCode::kInternal;
  }
}

}  // namespace hbrb::proto
