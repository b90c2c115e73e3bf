#include "loops_test_util.h"

#include "hbrb/eval/loop_eval.h"
#include "hbrb/features/features.h"
#include "hbrb/io/io.h"
#include "test_support.h"

namespace hbrb::testing {

VocabularyPtr InteropVocabulary() {
  static const VocabularyPtr vocabulary = [] {
    const std::filesystem::path path = DataPath("interop/dbow3-k10L5/vocabulary.yml.gz");
    return path.empty() ? VocabularyPtr() : LoadVocabulary(path.string()).vocabulary;
  }();
  return vocabulary;
}

const std::vector<Frame>& RtabmapFrames() {
  static const std::vector<Frame> frames = [] {
    const std::filesystem::path folder = DataPath("eval/rtabmap-loops/images");
    if (folder.empty()) return std::vector<Frame>();
    return ExtractFrames(ListImages({folder.string()}), OrbOptions{}, 0);
  }();
  return frames;
}

Frame FrameFromFile(const std::string& path, int max_features) {
  OrbOptions orb;
  orb.max_features = max_features;
  ImageFeatures features = ExtractOrbFromFile(path, orb);
  Frame frame;
  frame.descriptors = std::move(features.descriptors);
  frame.keypoints = std::move(features.keypoints);
  return frame;
}

}  // namespace hbrb::testing
