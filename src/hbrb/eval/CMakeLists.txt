# eval: vocabulary quality and loop-detection evaluation on real data (BMP
# ground truth, KITTI poses, PNG plots). Linked only by the tools and tests.
hbrb_add_library(eval
  SOURCES evaluate.cc homography_eval.cc loop_eval.cc
  PUBLIC hbrb_loops_lib
  PRIVATE opencv_imgproc opencv_imgcodecs)
