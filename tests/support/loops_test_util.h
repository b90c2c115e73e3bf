// Shared real-data fixtures of the loop tests, loaded once per process.
#pragma once

#include <string>
#include <vector>

#include "hbrb/core/vocabulary.h"
#include "hbrb/loops/loop_detector.h"

namespace hbrb::testing {

// The DBoW3 k=10 L=5 vocabulary of the interop data (null when absent).
VocabularyPtr InteropVocabulary();

// ORB frames (1000 features) of data/eval/rtabmap-loops/images in sequence
// order (empty when absent).
const std::vector<Frame>& RtabmapFrames();

// The frame of one image file with `max_features` ORB features.
Frame FrameFromFile(const std::string& path, int max_features = 1000);

}  // namespace hbrb::testing
