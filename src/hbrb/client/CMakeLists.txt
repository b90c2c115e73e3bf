# hbrb_client_lib: the C++ client of the service; hbrb_client: its command line.
hbrb_add_library(client
  SOURCES client.cc images.cc
  PUBLIC hbrb_rpc_lib hbrb_features_lib gRPC::grpc++)

# The command line is parsed by CLI11 (header-only).
find_package(CLI11 CONFIG REQUIRED)
add_executable(hbrb_client main.cc)
target_link_libraries(hbrb_client PRIVATE hbrb_client_lib hbrb_loops_lib hbrb_train_lib
                      hbrb_warnings CLI11::CLI11)
target_compile_definitions(hbrb_client PRIVATE HBRB_VERSION="${PROJECT_VERSION}")
install(TARGETS hbrb_client RUNTIME DESTINATION bin)
