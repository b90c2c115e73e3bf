hbrb_add_gtest(hbrb_place_test SOURCES place_index_test.cc place_store_test.cc record_log_test.cc
  LIBS hbrb_place_lib)
