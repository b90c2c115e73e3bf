# The command-line tools run as processes on real files.
hbrb_add_gtest(hbrb_tools_test SOURCES tools_test.cc LIBS hbrb_io_lib hbrb_train_lib)
target_include_directories(hbrb_tools_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../io)
target_compile_definitions(hbrb_tools_test PRIVATE
  HBRB_CONVERT_PATH="$<TARGET_FILE:hbrb_convert>"
  HBRB_INSPECT_PATH="$<TARGET_FILE:hbrb_inspect>"
  HBRB_TRAIN_PATH="$<TARGET_FILE:hbrb_train>"
  HBRB_EVAL_PATH="$<TARGET_FILE:hbrb_eval>"
  HBRB_LOOP_EVAL_PATH="$<TARGET_FILE:hbrb_loop_eval>"
  HBRB_TEST_VERSION="${PROJECT_VERSION}")
add_dependencies(hbrb_tools_test hbrb_convert hbrb_inspect hbrb_train hbrb_eval hbrb_loop_eval)
