hbrb_add_gtest(hbrb_core_test SOURCES
  vocabulary_test.cc transform_test.cc scoring_test.cc native_format_test.cc opencv_test.cc
  record_log_test.cc)
