# The command-line tools run as processes on real files.
find_package(nlohmann_json CONFIG REQUIRED)
hbrb_add_gtest(hbrb_tools_test SOURCES tools_test.cc
  LIBS hbrb_io_lib hbrb_train_lib nlohmann_json::nlohmann_json)
target_include_directories(hbrb_tools_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../io)
target_compile_definitions(hbrb_tools_test PRIVATE
  HBRB_CONVERT_PATH="$<TARGET_FILE:hbrb_convert>"
  HBRB_INSPECT_PATH="$<TARGET_FILE:hbrb_inspect>"
  HBRB_TRAIN_PATH="$<TARGET_FILE:hbrb_train>"
  HBRB_EVAL_PATH="$<TARGET_FILE:hbrb_eval>"
  HBRB_LOOP_EVAL_PATH="$<TARGET_FILE:hbrb_loop_eval>"
  HBRB_TEST_VERSION="${PROJECT_VERSION}")
add_dependencies(hbrb_tools_test hbrb_convert hbrb_inspect hbrb_train hbrb_eval hbrb_loop_eval)

# hbrb_client --json against a real hbrb_server process, hbrb_inspect --json.
hbrb_add_gtest(hbrb_client_json_test SOURCES client_json_test.cc
  LIBS hbrb_io_lib hbrb_client_lib nlohmann_json::nlohmann_json)
add_dependencies(hbrb_client_json_test hbrb_server hbrb_client hbrb_inspect)

# hbrb_train and hbrb_client train (against a real hbrb_server) on the same
# real images give the same bytes.
hbrb_add_gtest(hbrb_training_identity_test SOURCES training_identity_test.cc LIBS hbrb_io_lib)
add_dependencies(hbrb_training_identity_test hbrb_server hbrb_client hbrb_train)
