hbrb_add_gtest(hbrb_util_test SOURCES util_test.cc LIBS hbrb_util_lib)
