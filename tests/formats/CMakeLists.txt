hbrb_add_gtest(hbrb_formats_test SOURCES
  roundtrip_test.cc handmade_test.cc corrupt_test.cc interop_test.cc tools_test.cc
  LIBS ZLIB::ZLIB ${OpenCV_LIBS})
target_compile_definitions(hbrb_formats_test PRIVATE
  HBRB_CONVERT_PATH="$<TARGET_FILE:hbrb_convert>"
  HBRB_INSPECT_PATH="$<TARGET_FILE:hbrb_inspect>")
add_dependencies(hbrb_formats_test hbrb_convert hbrb_inspect)
