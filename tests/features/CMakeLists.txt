hbrb_add_gtest(hbrb_features_test SOURCES features_test.cc opencv_test.cc orb_options_test.cc
  LIBS hbrb_features_lib opencv_imgproc opencv_imgcodecs)
