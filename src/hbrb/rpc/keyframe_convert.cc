#include "hbrb/rpc/keyframe_convert.h"

#include <cmath>

#include "hbrb/util/error.h"

namespace hbrb::proto {

void ToProto(const keyframes::SharingKeyFrames& sharing, v1::SharingKeyFrames* out) {
  out->set_max_common_words(sharing.max_common_words);
  out->set_min_common_words(sharing.min_common_words);
  const int n = static_cast<int>(sharing.scored.size());
  out->mutable_ids()->Reserve(n);
  out->mutable_common_words()->Reserve(n);
  out->mutable_scores()->Reserve(n);
  for (const keyframes::ScoredKeyFrame& keyframe : sharing.scored) {
    out->add_ids(keyframe.id);
    out->add_common_words(keyframe.common_words);
    out->add_scores(keyframe.score);
  }
}

keyframes::SharingKeyFrames FromProto(const v1::SharingKeyFrames& sharing,
                                      const std::string& field) {
  const int n = sharing.ids_size();
  if (sharing.common_words_size() != n || sharing.scores_size() != n) {
    throw Error(ErrorCode::kInvalidArgument, field + ": " + std::to_string(n) + " ids but " +
                                                 std::to_string(sharing.common_words_size()) +
                                                 " counts and " +
                                                 std::to_string(sharing.scores_size()) + " scores");
  }
  if (sharing.min_common_words() > sharing.max_common_words()) {
    throw Error(ErrorCode::kInvalidArgument, field + ": min_common_words above max_common_words");
  }
  keyframes::SharingKeyFrames result;
  result.max_common_words = sharing.max_common_words();
  result.min_common_words = sharing.min_common_words();
  result.scored.reserve(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) {
    const std::uint32_t count = sharing.common_words(i);
    const float score = sharing.scores(i);
    if (count <= result.min_common_words || count > result.max_common_words ||
        !std::isfinite(score)) {
      throw Error(ErrorCode::kInvalidArgument,
                  field + ": keyframe " + std::to_string(sharing.ids(i)) + " at index " +
                      std::to_string(i) + " has a count or score out of range");
    }
    result.scored.push_back(keyframes::ScoredKeyFrame{sharing.ids(i), count, score});
  }
  return result;
}

}  // namespace hbrb::proto
