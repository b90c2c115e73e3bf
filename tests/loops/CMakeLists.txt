hbrb_add_gtest(hbrb_loops_test SOURCES
  loop_detector_test.cc loop_eval_test.cc loop_eval_tool_test.cc loops_test_util.cc)
target_compile_definitions(hbrb_loops_test PRIVATE
  HBRB_LOOP_EVAL_PATH="$<TARGET_FILE:hbrb_loop_eval>"
  HBRB_EVAL_PATH="$<TARGET_FILE:hbrb_eval>")
add_dependencies(hbrb_loops_test hbrb_loop_eval hbrb_eval)
