find_package(nlohmann_json CONFIG REQUIRED)
hbrb_add_gtest(hbrb_eval_test SOURCES evaluate_test.cc homography_eval_test.cc loop_eval_test.cc
  loop_eval_tool_test.cc pr_plot_test.cc
  LIBS hbrb_loops_test_support nlohmann_json::nlohmann_json)
target_compile_definitions(hbrb_eval_test PRIVATE
  HBRB_LOOP_EVAL_PATH="$<TARGET_FILE:hbrb_loop_eval>"
  HBRB_EVAL_PATH="$<TARGET_FILE:hbrb_eval>")
add_dependencies(hbrb_eval_test hbrb_loop_eval hbrb_eval)
