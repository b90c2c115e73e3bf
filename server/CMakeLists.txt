# hbrb_server_lib: the gRPC services; hbrb_server: the daemon.
add_library(hbrb_server_lib STATIC
  src/auth.cc
  src/database_registry.cc
  src/job_manager.cc
  src/loop_detectors.cc
  src/served_vocabulary.cc
  src/server.cc
  src/services.cc
  src/trainer.cc)
target_include_directories(hbrb_server_lib PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(hbrb_server_lib
  PUBLIC hbrb_proto_convert hbrb_proto hbrb_common gRPC::grpc++ gRPC::grpc++_reflection
         spdlog::spdlog
  PRIVATE hbrb_warnings)

add_executable(hbrb_server src/main.cc)
target_link_libraries(hbrb_server PRIVATE hbrb_server_lib hbrb_warnings)
install(TARGETS hbrb_server RUNTIME DESTINATION bin)
