# hbrb_server_lib: the gRPC services; hbrb_server: the daemon.
hbrb_add_library(server
  SOURCES access_log.cc active_vocabulary.cc auth.cc call_helpers.cc database_registry.cc job_manager.cc
          log_queue.cc
          metrics.cc place_database_service.cc served_vocabulary.cc server.cc trainer.cc
          training_service.cc vocabulary_service.cc keyframe_database_service.cc
  PUBLIC hbrb_rpc_lib hbrb_loops_lib hbrb_train_lib gRPC::grpc++ gRPC::grpc++_reflection
         spdlog::spdlog)
target_compile_definitions(hbrb_server_lib PUBLIC HBRB_VERSION="${PROJECT_VERSION}")

# The Prometheus endpoint is served by cpp-httplib (its header only in
# metrics.cc; its compile definitions must match the shared library's).
find_package(PkgConfig REQUIRED)
pkg_check_modules(HBRB_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
target_link_libraries(hbrb_server_lib PRIVATE PkgConfig::HBRB_HTTPLIB)

# The daemon's command line is parsed by CLI11 (header-only).
find_package(CLI11 CONFIG REQUIRED)
add_executable(hbrb_server main.cc)
target_link_libraries(hbrb_server PRIVATE hbrb_server_lib hbrb_warnings CLI11::CLI11)
install(TARGETS hbrb_server RUNTIME DESTINATION bin)

# TLS files are parsed with OpenSSL (the library gRPC uses) before the server
# starts, so a bad certificate or key is reported by name.
find_package(OpenSSL QUIET)
if(OpenSSL_FOUND)
  target_link_libraries(hbrb_server_lib PRIVATE OpenSSL::Crypto)
  target_compile_definitions(hbrb_server_lib PRIVATE HBRB_HAVE_OPENSSL=1)
endif()
