// The ORB extraction flags of every program that reads images (hbrb_train,
// hbrb_eval, its loops command and every hbrb_client command that reads
// images): one set of names, ranges and help texts. Header-only, for programs
// that link CLI11.
#pragma once

#include <string>

#include "hbrb/features/features.h"
#include "hbrb/util/cli.h"

namespace hbrb::cli {

// Adds the flags of `orb` to `app` in a help group "ORB extraction", their
// defaults shown; the ranges are OrbOptions::Check()'s.
inline void AddOrbFlags(CLI::App& app, OrbOptions& orb) {
  const std::string group = "ORB extraction";
  // --max-features is the name hbrb_client used first.
  AddNumber(app, "--features,--max-features", orb.max_features, "keypoints kept per image", 1,
            1 << 20)
      ->group(group);
  AddNumber(app, "--scale-factor", orb.scale_factor, "pyramid decimation ratio (above 1)", 1.0001f,
            16.0f)
      ->group(group);
  AddNumber(app, "--levels", orb.levels, "pyramid levels", 1, 32)->group(group);
  AddNumber(app, "--edge-threshold", orb.edge_threshold, "border without keypoints, pixels", 0,
            1 << 16)
      ->group(group);
  AddNumber(app, "--first-level", orb.first_level, "pyramid level of the source image", 0, 32)
      ->group(group);
  AddNumber(app, "--wta-k", orb.wta_k, "points compared per descriptor element", 2, 4)
      ->group(group);
  app.add_option_function<std::string>(
         "--score", [&orb](const std::string& score) { orb.harris_score = score == "harris"; },
         "keypoint ranking (default harris)")
      ->check(CLI::IsMember({"harris", "fast"}))
      ->group(group);
  AddNumber(app, "--patch-size", orb.patch_size, "oriented BRIEF patch size", 2, 1 << 16)
      ->group(group);
  AddNumber(app, "--fast-threshold", orb.fast_threshold, "FAST threshold", 0, 255)->group(group);
  app.add_flag("--distribute", orb.distribute,
               "ORB-SLAM's keypoint distribution (a grid of cells per level, a quadtree)")
      ->group(group);
  AddNumber(app, "--min-fast-threshold", orb.min_fast_threshold,
            "FAST threshold of cells without corners (with --distribute)", 0, 255)
      ->group(group);
  AddReal(app, "--upscale", orb.upscale,
          "enlarge each image by this factor first (1 to 8; 2 on 160x120 images gives\n"
          "several times more keypoints)",
          CLI::Range(1.0, 8.0))
      ->group(group);
}

}  // namespace hbrb::cli
