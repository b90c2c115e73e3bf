// A robot that closes loops the way ORB-SLAM's tracking and loop closing do,
// with hbrb_server holding the vocabulary and the keyframe database. C++11,
// public API only (hbrb/dbow2_compat.h) plus OpenCV.
//
// Every image becomes a keyframe: ORB features, then one ProcessKeyFrame
// round trip (bag of words, feature vector, loop candidates, keyframe added).
// Covisibility stands in for ORB-SLAM's map points: a keyframe is connected to
// the ten before it, and its best covisible keyframes are its temporal
// neighbours, closer first. Loop closing then follows ORB-SLAM: no detection
// in the first 10 keyframes, candidate groups (a candidate and its covisible
// keyframes) must be consistent over 3 further keyframes, and the accepted
// candidate is verified geometrically (matches within FeatureVector nodes,
// ratio test, fundamental matrix by RANSAC) before the loop is printed.
//
// Usage: orbslam_robot SERVER GROUND_TRUTH|- IMAGE...
//   SERVER        host:port of hbrb_server
//   GROUND_TRUTH  a loop matrix image (row i, column j white: image i revisits
//                 image j, 0-based), or - for none
//   IMAGE...      the sequence, in order
#include <algorithm>
#include <cstdio>
#include <iostream>
#include <map>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <set>
#include <string>
#include <vector>

#include "hbrb/dbow2_compat.h"

namespace {

using hbrb::client::KeyFrameId;

struct KeyFrame {
  std::vector<cv::KeyPoint> keypoints;
  cv::Mat descriptors;  // N x 32, CV_8U.
  hbrb::dbow2::FeatureVector features;
};

const int kCovisibilityConsistency = 3;  // ORB-SLAM's mnCovisibilityConsistencyTh.
const int kMinInliers = 20;
// Keyframes before a new one that it sees the same map points as: its
// connected keyframes, excluded from its loop candidates.
const KeyFrameId kConnected = 10;

std::vector<KeyFrameId> Neighbours(KeyFrameId id, KeyFrameId count, std::size_t n) {
  std::vector<KeyFrameId> result;
  for (KeyFrameId d = 1; d <= 5 && result.size() < n; ++d) {
    if (id >= d) result.push_back(id - d);
    if (id + d < count && result.size() < n) result.push_back(id + d);
  }
  return result;
}

// ORB-SLAM's SearchByBoW in spirit: features matched only within the same
// FeatureVector node, Hamming <= 50, best below 0.75 x the second best.
int VerifiedInliers(const KeyFrame& a, const KeyFrame& b) {
  std::vector<cv::Point2f> pa, pb;
  std::map<unsigned int, std::vector<unsigned int> >::const_iterator ia = a.features.begin();
  std::map<unsigned int, std::vector<unsigned int> >::const_iterator ib = b.features.begin();
  while (ia != a.features.end() && ib != b.features.end()) {
    if (ia->first < ib->first) {
      ++ia;
    } else if (ib->first < ia->first) {
      ++ib;
    } else {
      for (std::size_t i = 0; i < ia->second.size(); ++i) {
        const int fa = static_cast<int>(ia->second[i]);
        int best = 257, second = 257, best_index = -1;
        for (std::size_t j = 0; j < ib->second.size(); ++j) {
          const int fb = static_cast<int>(ib->second[j]);
          const int distance = static_cast<int>(
              cv::norm(a.descriptors.row(fa), b.descriptors.row(fb), cv::NORM_HAMMING));
          if (distance < best) {
            second = best;
            best = distance;
            best_index = fb;
          } else if (distance < second) {
            second = distance;
          }
        }
        if (best_index >= 0 && best <= 50 && best < 0.75 * second) {
          pa.push_back(a.keypoints[fa].pt);
          pb.push_back(b.keypoints[best_index].pt);
        }
      }
      ++ia;
      ++ib;
    }
  }
  if (pa.size() < 8) return 0;
  std::vector<unsigned char> inliers;
  cv::findFundamentalMat(pa, pb, cv::FM_RANSAC, 2.0, 0.99, inliers);
  return cv::countNonZero(inliers);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 4) {
    std::cerr << "usage: orbslam_robot SERVER GROUND_TRUTH|- IMAGE...\n";
    return 2;
  }
  const std::string ground_truth_path = argv[2];
  std::vector<std::string> images(argv + 3, argv + argc);
  cv::Mat ground_truth;
  if (ground_truth_path != "-") {
    ground_truth = cv::imread(ground_truth_path, cv::IMREAD_GRAYSCALE);
    if (ground_truth.empty()) {
      std::cerr << "cannot read " << ground_truth_path << "\n";
      return 1;
    }
  }
  try {
    hbrb::client::ClientOptions options;
    options.server = argv[1];
    // The server may still be loading its vocabulary: the first call waits.
    options.wait_for_ready = true;
    options.deadline = std::chrono::milliseconds(120000);
    const hbrb::client::Connection connection = hbrb::client::Connection::Open(options);
    hbrb::client::KeyFrameDatabaseClient database(connection, "orbslam_robot");
    database.clear();
    const KeyFrameId count = static_cast<KeyFrameId>(images.size());
    const hbrb::client::BestCovisibles covisibles = [count](KeyFrameId id) {
      return Neighbours(id, count, 10);
    };
    cv::Ptr<cv::ORB> orb = cv::ORB::create(1000, 1.2f, 8, 31, 0, 2, cv::ORB::HARRIS_SCORE, 31, 20);
    std::vector<KeyFrame> keyframes;
    // Candidate groups of the previous keyframe and their consistency.
    std::vector<std::pair<std::set<KeyFrameId>, int> > groups;
    int loops = 0, correct = 0;
    for (KeyFrameId id = 0; id < count; ++id) {
      KeyFrame keyframe;
      const cv::Mat image = cv::imread(images[id], cv::IMREAD_GRAYSCALE);
      if (image.empty()) {
        std::cerr << "cannot read " << images[id] << "\n";
        return 1;
      }
      orb->detectAndCompute(image, cv::noArray(), keyframe.keypoints, keyframe.descriptors);
      std::vector<KeyFrameId> connected;
      for (KeyFrameId d = 1; d <= kConnected && d <= id; ++d) connected.push_back(id - d);
      const hbrb::client::ProcessedKeyFrame processed = database.ProcessKeyFrame(
          id, keyframe.descriptors.ptr(), static_cast<std::size_t>(keyframe.descriptors.rows),
          connected, covisibles);
      keyframe.features = processed.features;
      keyframes.push_back(keyframe);
      if (id < 10) continue;  // ORB-SLAM waits for 10 keyframes.

      // Consistency of candidate groups (ORB-SLAM's LoopClosing::DetectLoop).
      std::vector<std::pair<std::set<KeyFrameId>, int> > current;
      KeyFrameId accepted = 0;
      bool enough = false;
      for (std::size_t c = 0; c < processed.loop_candidates.size(); ++c) {
        const KeyFrameId candidate = processed.loop_candidates[c];
        std::set<KeyFrameId> group;
        group.insert(candidate);
        const std::vector<KeyFrameId> around = covisibles(candidate);
        group.insert(around.begin(), around.end());
        int consistency = 0;
        bool consistent_with_previous = false;
        for (std::size_t g = 0; g < groups.size() && !consistent_with_previous; ++g) {
          for (std::set<KeyFrameId>::const_iterator it = group.begin(); it != group.end(); ++it) {
            if (groups[g].first.count(*it)) {
              consistency = groups[g].second + 1;
              consistent_with_previous = true;
              break;
            }
          }
        }
        current.push_back(std::make_pair(group, consistency));
        if (consistency >= kCovisibilityConsistency && !enough) {
          enough = true;
          accepted = candidate;
        }
      }
      groups = current;
      if (!enough) continue;
      const int inliers = VerifiedInliers(keyframes[id], keyframes[accepted]);
      if (inliers < kMinInliers) continue;
      ++loops;
      std::string verdict;
      if (!ground_truth.empty()) {
        const bool right =
            static_cast<int>(id) < ground_truth.rows &&
            static_cast<int>(accepted) < ground_truth.cols &&
            ground_truth.at<unsigned char>(static_cast<int>(id), static_cast<int>(accepted)) > 127;
        correct += right;
        verdict = right ? " (true loop)" : " (false loop)";
      }
      std::cout << "loop: keyframe " << id << " closes on keyframe " << accepted << ", " << inliers
                << " inliers, min score " << processed.min_score << verdict << "\n";
      groups.clear();  // ORB-SLAM starts over after a loop.
    }
    std::cout << "verified loops: " << loops;
    if (!ground_truth.empty()) std::cout << ", true: " << correct << ", false: " << loops - correct;
    std::cout << "\n";
    database.drop();
  } catch (const std::exception& e) {
    std::cerr << "orbslam_robot: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
