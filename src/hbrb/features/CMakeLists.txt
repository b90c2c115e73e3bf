# features: ORB extraction from images and cv::Mat packing. OpenCV is public:
# the headers take cv::Mat.
hbrb_add_library(features
  SOURCES features.cc opencv.cc
  PUBLIC hbrb_train_lib opencv_core
  PRIVATE opencv_imgproc opencv_imgcodecs opencv_features2d)
