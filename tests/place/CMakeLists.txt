hbrb_add_gtest(hbrb_place_test SOURCES place_index_test.cc place_store_test.cc record_log_test.cc
  LIBS hbrb_place_lib)

# The place index before its posting lists were compacted: the reference of
# the compact index's tests and of place_index_bench.
add_library(hbrb_place_baseline STATIC baseline_place_index.cc)
target_include_directories(hbrb_place_baseline PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(hbrb_place_baseline PUBLIC hbrb_place_lib PRIVATE hbrb_warnings)
hbrb_add_gtest(hbrb_place_compact_test SOURCES place_index_compact_test.cc
  LIBS hbrb_place_baseline hbrb_loops_test_support)
