#include "hbrb/rpc/convert.h"

#include <algorithm>
#include <cmath>
#include <limits>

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

void ToProto(const LoopDetectorOptions& options, v1::LoopOptions* out) {
  out->mutable_recent_exclusion()->set_value(options.recent_exclusion);
  out->mutable_max_results()->set_value(options.max_results);
  out->mutable_min_score()->set_value(options.min_score);
  out->mutable_normalize_scores()->set_value(options.normalize_scores);
  out->mutable_min_prior_score()->set_value(options.min_prior_score);
  out->mutable_min_normalized_score()->set_value(options.min_normalized_score);
  out->mutable_island_gap()->set_value(options.island_gap);
  out->mutable_min_island_size()->set_value(options.min_island_size);
  out->mutable_temporal_consistency()->set_value(options.temporal_consistency);
  out->mutable_max_island_distance()->set_value(options.max_island_distance);
  out->mutable_max_query_gap()->set_value(options.max_query_gap);
  out->mutable_verify_geometry()->set_value(options.verify_geometry);
  const GeometryOptions& geometry = options.geometry;
  v1::GeometryOptions* out_geometry = out->mutable_geometry();
  out_geometry->mutable_levelsup()->set_value(geometry.levelsup);
  out_geometry->mutable_max_hamming()->set_value(geometry.max_hamming);
  out_geometry->mutable_ratio()->set_value(geometry.ratio);
  out_geometry->mutable_check_orientation()->set_value(geometry.check_orientation);
  out_geometry->mutable_orientation_bins()->set_value(geometry.orientation_bins);
  out_geometry->mutable_min_inliers()->set_value(geometry.min_inliers);
  out_geometry->mutable_min_inlier_ratio()->set_value(geometry.min_inlier_ratio);
  out_geometry->mutable_ransac_threshold()->set_value(geometry.ransac_threshold);
  out_geometry->mutable_ransac_confidence()->set_value(geometry.ransac_confidence);
  out_geometry->mutable_ransac_max_iterations()->set_value(geometry.ransac_max_iterations);
}

LoopDetectorOptions FromProto(const v1::LoopOptions& options) {
  LoopDetectorOptions result;
  if (options.has_recent_exclusion()) result.recent_exclusion = options.recent_exclusion().value();
  if (options.has_max_results()) result.max_results = options.max_results().value();
  if (options.has_min_score()) result.min_score = options.min_score().value();
  if (options.has_normalize_scores()) result.normalize_scores = options.normalize_scores().value();
  if (options.has_min_prior_score()) result.min_prior_score = options.min_prior_score().value();
  if (options.has_min_normalized_score()) {
    result.min_normalized_score = options.min_normalized_score().value();
  }
  if (options.has_island_gap()) result.island_gap = options.island_gap().value();
  if (options.has_min_island_size()) result.min_island_size = options.min_island_size().value();
  if (options.has_temporal_consistency()) {
    result.temporal_consistency = options.temporal_consistency().value();
  }
  if (options.has_max_island_distance()) {
    result.max_island_distance = options.max_island_distance().value();
  }
  if (options.has_max_query_gap()) result.max_query_gap = options.max_query_gap().value();
  if (options.has_verify_geometry()) result.verify_geometry = options.verify_geometry().value();
  const v1::GeometryOptions& geometry = options.geometry();
  GeometryOptions& out = result.geometry;
  if (geometry.has_levelsup()) out.levelsup = geometry.levelsup().value();
  if (geometry.has_max_hamming()) out.max_hamming = geometry.max_hamming().value();
  if (geometry.has_ratio()) out.ratio = geometry.ratio().value();
  if (geometry.has_check_orientation())
    out.check_orientation = geometry.check_orientation().value();
  if (geometry.has_orientation_bins()) out.orientation_bins = geometry.orientation_bins().value();
  if (geometry.has_min_inliers()) out.min_inliers = geometry.min_inliers().value();
  if (geometry.has_min_inlier_ratio()) out.min_inlier_ratio = geometry.min_inlier_ratio().value();
  if (geometry.has_ransac_threshold()) out.ransac_threshold = geometry.ransac_threshold().value();
  if (geometry.has_ransac_confidence()) {
    out.ransac_confidence = geometry.ransac_confidence().value();
  }
  if (geometry.has_ransac_max_iterations()) {
    out.ransac_max_iterations = geometry.ransac_max_iterations().value();
  }
  return result;
}

void ToProto(const Frame& frame, v1::Frame* out) {
  out->set_descriptors(frame.descriptors.data(), frame.descriptors.size());
  out->clear_keypoints();
  out->mutable_keypoints()->Reserve(static_cast<int>(frame.keypoints.size()));
  for (const Keypoint& keypoint : frame.keypoints) {
    v1::Keypoint* proto_keypoint = out->add_keypoints();
    proto_keypoint->set_x(keypoint.x);
    proto_keypoint->set_y(keypoint.y);
    proto_keypoint->set_angle(keypoint.angle);
    proto_keypoint->set_octave(keypoint.octave);
  }
  if (frame.timestamp.has_value()) {
    out->mutable_timestamp()->set_value(*frame.timestamp);
  } else {
    out->clear_timestamp();
  }
}

Frame FromProto(const v1::Frame& frame, const std::string& field) {
  const std::size_t n = DescriptorCount(frame.descriptors(), field + ".descriptors");
  if (frame.keypoints_size() != 0 && static_cast<std::size_t>(frame.keypoints_size()) != n) {
    throw Error(ErrorCode::kInvalidArgument,
                field + ".keypoints: " + std::to_string(frame.keypoints_size()) +
                    " keypoints for " + std::to_string(n) +
                    " descriptors (give one per descriptor, or none without geometry)");
  }
  Frame result;
  result.descriptors.assign(frame.descriptors().begin(), frame.descriptors().end());
  result.keypoints.reserve(n);
  for (const v1::Keypoint& keypoint : frame.keypoints()) {
    Keypoint out;
    out.x = keypoint.x();
    out.y = keypoint.y();
    out.angle = keypoint.angle();
    out.octave = keypoint.octave();
    result.keypoints.push_back(out);
  }
  if (frame.has_timestamp()) result.timestamp = frame.timestamp().value();
  return result;
}

v1::LoopStatus ToProto(LoopStatus status) {
  switch (status) {
    case LoopStatus::kLoop:
      return v1::LOOP_STATUS_LOOP;
    case LoopStatus::kTooEarly:
      return v1::LOOP_STATUS_TOO_EARLY;
    case LoopStatus::kNoCandidate:
      return v1::LOOP_STATUS_NO_CANDIDATE;
    case LoopStatus::kNotConsistent:
      return v1::LOOP_STATUS_NOT_CONSISTENT;
    case LoopStatus::kFailedGeometry:
      return v1::LOOP_STATUS_FAILED_GEOMETRY;
  }
  return v1::LOOP_STATUS_UNSPECIFIED;
}

LoopStatus FromProto(v1::LoopStatus status) {
  switch (status) {
    case v1::LOOP_STATUS_LOOP:
      return LoopStatus::kLoop;
    case v1::LOOP_STATUS_TOO_EARLY:
      return LoopStatus::kTooEarly;
    case v1::LOOP_STATUS_NO_CANDIDATE:
      return LoopStatus::kNoCandidate;
    case v1::LOOP_STATUS_NOT_CONSISTENT:
      return LoopStatus::kNotConsistent;
    case v1::LOOP_STATUS_FAILED_GEOMETRY:
      return LoopStatus::kFailedGeometry;
    default:
      throw Error(ErrorCode::kInvalidArgument,
                  "status: " + std::to_string(static_cast<int>(status)) + " is not a loop status");
  }
}

void ToProto(const LoopResult& result, v1::DetectLoopResponse* out) {
  out->set_status(ToProto(result.status));
  out->set_query_entry_id(result.query_id);
  out->set_added(result.added);
  if (result.top_entry.has_value()) {
    out->mutable_top_entry_id()->set_value(*result.top_entry);
  } else {
    out->clear_top_entry_id();
  }
  out->set_top_score(result.top_score);
  out->set_prior_score(result.prior_score);
  out->set_match_entry_id(result.match);
  out->set_score(result.score);
  out->set_normalized_score(result.normalized_score);
  out->set_island_first(result.island_first);
  out->set_island_last(result.island_last);
  out->set_island_score(result.island_score);
  out->set_consistent_queries(static_cast<std::uint32_t>(result.consistent_queries));
  out->set_matches(result.matches);
  out->set_inliers(result.inliers);
  out->mutable_fundamental()->Assign(result.fundamental.begin(), result.fundamental.end());
  if (result.match_timestamp.has_value()) {
    out->mutable_match_timestamp()->set_value(*result.match_timestamp);
  } else {
    out->clear_match_timestamp();
  }
}

LoopResult FromProto(const v1::DetectLoopResponse& response) {
  LoopResult result;
  result.status = FromProto(response.status());
  result.query_id = response.query_entry_id();
  result.added = response.added();
  if (response.has_top_entry_id()) result.top_entry = response.top_entry_id().value();
  result.top_score = response.top_score();
  result.prior_score = response.prior_score();
  result.match = response.match_entry_id();
  result.score = response.score();
  result.normalized_score = response.normalized_score();
  result.island_first = response.island_first();
  result.island_last = response.island_last();
  result.island_score = response.island_score();
  result.consistent_queries = static_cast<int>(response.consistent_queries());
  result.matches = response.matches();
  result.inliers = response.inliers();
  if (response.fundamental_size() != 0) {
    if (static_cast<std::size_t>(response.fundamental_size()) != result.fundamental.size()) {
      throw Error(
          ErrorCode::kInvalidArgument,
          "fundamental: " + std::to_string(response.fundamental_size()) + " values (expected 9)");
    }
    std::copy(response.fundamental().begin(), response.fundamental().end(),
              result.fundamental.begin());
  }
  if (response.has_match_timestamp()) result.match_timestamp = response.match_timestamp().value();
  return result;
}

namespace {

// A required enum of a response: UNSPECIFIED is as bad as an unknown value.
template <typename T>
T Required(const std::optional<T>& value, const char* field) {
  if (!value.has_value()) throw Error(ErrorCode::kInvalidArgument, std::string(field) + ": unset");
  return *value;
}

}  // namespace

std::string ScoringName(ScoringType scoring) { return v1::Scoring_Name(ToProto(scoring)); }

std::string WeightingName(WeightingType weighting) {
  return v1::Weighting_Name(ToProto(weighting));
}

std::string JobStateName(JobState state) { return v1::JobState_Name(ToProto(state)); }

void ToProto(const VocabularyInfo& info, v1::InfoResponse* out) {
  out->set_k(static_cast<std::uint32_t>(info.k));
  out->set_l(static_cast<std::uint32_t>(info.L));
  out->set_num_words(info.num_words);
  out->set_num_nodes(info.num_nodes);
  out->set_scoring(ToProto(info.scoring));
  out->set_weighting(ToProto(info.weighting));
  out->set_checksum(info.checksum);
  out->set_source_format(ToProto(info.source_format));
  out->set_source(info.source);
  out->set_server_version(info.server_version);
  out->set_memory_bytes(info.memory_bytes);
  out->set_dead_words(info.dead_words);
  out->clear_nodes_at_depth();
  for (std::uint64_t count : info.nodes_at_depth) out->add_nodes_at_depth(count);
}

VocabularyInfo FromProto(const v1::InfoResponse& info) {
  VocabularyInfo result;
  result.k = static_cast<int>(info.k());
  result.L = static_cast<int>(info.l());
  result.num_words = info.num_words();
  result.num_nodes = info.num_nodes();
  result.scoring = Required(FromProto(info.scoring()), "scoring");
  result.weighting = Required(FromProto(info.weighting()), "weighting");
  result.checksum = info.checksum();
  result.source_format = Required(FromProto(info.source_format()), "source_format");
  result.source = info.source();
  result.server_version = info.server_version();
  result.memory_bytes = info.memory_bytes();
  result.dead_words = info.dead_words();
  result.nodes_at_depth.assign(info.nodes_at_depth().begin(), info.nodes_at_depth().end());
  return result;
}

void ToProto(const DatabaseInfo& info, v1::DatabaseInfo* out) {
  out->set_name(info.name);
  out->set_entries(info.entries);
  out->set_vocabulary_checksum(info.vocabulary_checksum);
  out->set_next_entry_id(info.next_entry_id);
  out->set_usable(info.usable);
}

DatabaseInfo FromProto(const v1::DatabaseInfo& info) {
  return DatabaseInfo{info.name(), info.entries(), info.vocabulary_checksum(), info.next_entry_id(),
                      info.usable()};
}

void ToProto(const UnavailableDatabase& database, v1::UnavailableDatabase* out) {
  out->set_name(database.name);
  out->set_error(database.error);
}

UnavailableDatabase FromProto(const v1::UnavailableDatabase& database) {
  return UnavailableDatabase{database.name(), database.error()};
}

DatabaseQueryOptions QueryOptionsFromProto(const v1::QueryRequest& request) {
  DatabaseQueryOptions options;
  options.max_results = request.max_results() == 0 ? 10 : request.max_results();
  if (request.max_id() > 0) options.max_id = request.max_id();
  options.min_score = request.min_score();
  return options;
}

void ToProto(const DatabaseQueryOptions& options, bool with_metadata, v1::QueryRequest* out) {
  out->set_max_results(static_cast<std::uint32_t>(options.max_results));
  if (options.max_id.has_value()) out->set_max_id(*options.max_id);
  out->set_min_score(options.min_score);
  out->set_with_metadata(with_metadata);
}

void ToProto(const DatabaseQueryResult& hit, bool with_metadata, v1::QueryResult* out) {
  out->set_entry_id(hit.entry);
  out->set_score(hit.score);
  out->set_timestamp(hit.metadata.timestamp);
  if (with_metadata) out->set_metadata(hit.metadata.data);
}

QueryHit FromProto(const v1::QueryResult& result) {
  return QueryHit{result.entry_id(), result.score(), result.timestamp(), result.metadata()};
}

TransformResult FromProto(const v1::TransformResponse& response) {
  TransformResult result;
  result.bow = FromProto(response.bow(), "response.bow");
  result.features = FromProto(response.features());
  result.vocabulary_checksum = response.vocabulary_checksum();
  return result;
}

namespace {

v1::Clusterer ToProto(Clusterer clusterer) {
  switch (clusterer) {
    case Clusterer::kHbrb:
      return v1::CLUSTERER_HBRB;
    case Clusterer::kKMajority:
      return v1::CLUSTERER_KMAJORITY;
    case Clusterer::kLocalBrb:
      return v1::CLUSTERER_LOCAL_BRB;
    case Clusterer::kConsistent:
      return v1::CLUSTERER_CONSISTENT;
  }
  return v1::CLUSTERER_UNSPECIFIED;
}

std::optional<Clusterer> FromProto(v1::Clusterer clusterer) {
  switch (clusterer) {
    case v1::CLUSTERER_UNSPECIFIED:
      return std::nullopt;
    case v1::CLUSTERER_HBRB:
      return Clusterer::kHbrb;
    case v1::CLUSTERER_KMAJORITY:
      return Clusterer::kKMajority;
    case v1::CLUSTERER_LOCAL_BRB:
      return Clusterer::kLocalBrb;
    case v1::CLUSTERER_CONSISTENT:
      return Clusterer::kConsistent;
    default:
      break;
  }
  throw Error(ErrorCode::kInvalidArgument, "options.clusterer: unknown value");
}

}  // namespace

void ToProto(const TrainingJobOptions& options, v1::TrainOptions* out) {
  out->set_k(static_cast<std::uint32_t>(options.k));
  out->set_l(static_cast<std::uint32_t>(options.L));
  out->set_clusterer(options.clusterer.has_value() ? ToProto(*options.clusterer)
                                                   : v1::CLUSTERER_UNSPECIFIED);
  out->set_seed(options.seed);
  out->set_weighting(options.weighting.has_value() ? ToProto(*options.weighting)
                                                   : v1::WEIGHTING_UNSPECIFIED);
  out->set_scoring(options.scoring.has_value() ? ToProto(*options.scoring)
                                               : v1::SCORING_UNSPECIFIED);
  out->set_max_iterations(static_cast<std::uint32_t>(options.max_iterations));
  out->set_label(options.label);
  out->set_threads(static_cast<std::uint32_t>(options.threads));
}

TrainingJobOptions FromProto(const v1::TrainOptions& options) {
  // The trainer's limits (train.h, from util/limits.h), checked before the
  // unsigned wire values are narrowed.
  if (options.k() < static_cast<std::uint32_t>(kTrainMinK) ||
      options.k() > static_cast<std::uint32_t>(kTrainMaxK)) {
    throw Error(ErrorCode::kInvalidArgument, "options.k: " + std::to_string(options.k()) +
                                                 " (must be " + std::to_string(kTrainMinK) +
                                                 " to " + std::to_string(kTrainMaxK) + ")");
  }
  if (options.l() < static_cast<std::uint32_t>(kTrainMinL) ||
      options.l() > static_cast<std::uint32_t>(kTrainMaxL)) {
    throw Error(ErrorCode::kInvalidArgument, "options.L: " + std::to_string(options.l()) +
                                                 " (must be " + std::to_string(kTrainMinL) +
                                                 " to " + std::to_string(kTrainMaxL) + ")");
  }
  TrainingJobOptions result;
  result.k = static_cast<int>(options.k());
  result.L = static_cast<int>(options.l());
  result.clusterer = FromProto(options.clusterer());
  result.scoring = FromProto(options.scoring());
  result.weighting = FromProto(options.weighting());
  result.seed = options.seed();
  // Both are unsigned on the wire; a value past INT_MAX saturates rather
  // than turning negative.
  result.max_iterations = static_cast<int>(
      std::min<std::uint32_t>(options.max_iterations(), std::numeric_limits<int>::max()));
  result.threads =
      static_cast<int>(std::min<std::uint32_t>(options.threads(), std::numeric_limits<int>::max()));
  result.label = options.label();
  return result;
}

v1::JobState ToProto(JobState state) {
  switch (state) {
    case JobState::kQueued:
      return v1::JOB_STATE_QUEUED;
    case JobState::kRunning:
      return v1::JOB_STATE_RUNNING;
    case JobState::kSucceeded:
      return v1::JOB_STATE_SUCCEEDED;
    case JobState::kFailed:
      return v1::JOB_STATE_FAILED;
    case JobState::kCancelled:
      return v1::JOB_STATE_CANCELLED;
  }
  return v1::JOB_STATE_UNSPECIFIED;
}

JobState FromProto(v1::JobState state) {
  switch (state) {
    case v1::JOB_STATE_QUEUED:
      return JobState::kQueued;
    case v1::JOB_STATE_RUNNING:
      return JobState::kRunning;
    case v1::JOB_STATE_SUCCEEDED:
      return JobState::kSucceeded;
    case v1::JOB_STATE_FAILED:
      return JobState::kFailed;
    case v1::JOB_STATE_CANCELLED:
      return JobState::kCancelled;
    default:
      break;
  }
  throw Error(ErrorCode::kInvalidArgument,
              "state: unknown value " + std::to_string(static_cast<int>(state)));
}

void ToProto(const TrainingJob& job, v1::JobStatus* out) {
  out->set_job_id(job.id);
  out->set_state(ToProto(job.state));
  out->set_progress(job.progress);
  out->set_stage(job.stage);
  out->set_message(job.message);
  out->set_images(job.images);
  out->set_descriptors(job.descriptors);
  ToProto(job.options, out->mutable_options());
  out->set_vocabulary_checksum(job.vocabulary_checksum);
  out->set_num_words(job.num_words);
  out->set_active(job.active);
}

TrainingJob FromProto(const v1::JobStatus& job) {
  TrainingJob result;
  result.id = job.job_id();
  result.state = FromProto(job.state());
  result.progress = job.progress();
  result.stage = job.stage();
  result.message = job.message();
  result.images = job.images();
  result.descriptors = job.descriptors();
  result.options = FromProto(job.options());
  result.vocabulary_checksum = job.vocabulary_checksum();
  result.num_words = job.num_words();
  result.active = job.active();
  return result;
}

std::string Abbreviate(std::string_view text, std::size_t max) {
  if (text.size() <= max) return std::string(text);
  return std::string(text.substr(0, max)) + "... (" + std::to_string(text.size()) + " bytes)";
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
  return grpc::Status(code, Abbreviate(error.what(), kMaxStatusMessage));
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
