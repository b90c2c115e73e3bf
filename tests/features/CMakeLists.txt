hbrb_add_gtest(hbrb_features_test SOURCES features_test.cc opencv_test.cc LIBS hbrb_features_lib)
