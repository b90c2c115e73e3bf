hbrb_add_gtest(hbrb_core_test SOURCES
  vocabulary_test.cc transform_test.cc scoring_test.cc native_format_test.cc
  LIBS hbrb_core_lib)
