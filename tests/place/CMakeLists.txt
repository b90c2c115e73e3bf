hbrb_add_gtest(hbrb_place_test SOURCES database_test.cc durable_database_test.cc record_log_test.cc
  LIBS hbrb_place_lib)
