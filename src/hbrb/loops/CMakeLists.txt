# loops: DLoopDetector-style loop detection with geometric verification.
hbrb_add_library(loops
  SOURCES loop_detector.cc
  PUBLIC hbrb_place_lib hbrb_features_lib
  PRIVATE opencv_calib3d)
