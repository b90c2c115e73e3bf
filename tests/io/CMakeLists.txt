hbrb_add_gtest(hbrb_io_test SOURCES
  roundtrip_test.cc handmade_test.cc corrupt_test.cc interop_test.cc limits_test.cc
  identity_test.cc
  LIBS hbrb_io_lib hbrb_features_lib ZLIB::ZLIB)
