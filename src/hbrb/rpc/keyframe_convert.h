// Conversions between the keyframe database messages of
// proto/hbrb/v1/keyframes.proto and the keyframes library.
#pragma once

#include <string>

#include "hbrb/keyframes/keyframe_database.h"
#include "hbrb/v1/keyframes.pb.h"

namespace hbrb::proto {

void ToProto(const keyframes::SharingKeyFrames& sharing, v1::SharingKeyFrames* out);
// Validates (parallel arrays of equal length, finite scores, counts above
// min_common_words and at most max_common_words) and converts; throws Error
// (kInvalidArgument) naming `field`.
keyframes::SharingKeyFrames FromProto(const v1::SharingKeyFrames& sharing,
                                      const std::string& field);

}  // namespace hbrb::proto
