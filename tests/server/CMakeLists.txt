# Integration tests of the service (server and client): real servers on loopback ports, the C++
# client, the executables, and an independent Python client.
hbrb_add_gtest(hbrb_service_test
  SOURCES service_test.cc security_test.cc process_test.cc durability_service_test.cc
  LIBS hbrb_server_lib hbrb_client_lib hbrb_loops_test_support)
add_dependencies(hbrb_service_test hbrb_server hbrb_client)

# The Python client generates its own stubs from the .proto with Debian's
# grpcio-tools and talks to a real hbrb_server process.
add_test(NAME service_python_client
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/python/client_test.py
          --server $<TARGET_FILE:hbrb_server>
          --proto-dir ${HBRB_PROTO_DIR}
          --data-dir ${HBRB_DATA_DIR})
set_tests_properties(service_python_client PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 120)

# DetectLoop against an in-process LoopDetector on real frames (the loop
# tests' fixtures).
hbrb_add_gtest(hbrb_loop_service_test
  SOURCES loop_service_test.cc
  LIBS hbrb_server_lib hbrb_client_lib hbrb_loops_test_support)

# The registry's start-up on real data directories.
hbrb_add_gtest(hbrb_registry_test SOURCES registry_test.cc LIBS hbrb_server_lib)

# Hostile clients: thread, memory and lock exhaustion, huge echoed input,
# unauthenticated huge requests, port and TLS-file mistakes.
hbrb_add_gtest(hbrb_hostile_test
  SOURCES hostile_test.cc
  LIBS hbrb_server_lib hbrb_client_lib)
add_dependencies(hbrb_hostile_test hbrb_server)

# A server restarted on the same vocabulary in every other format keeps its
# databases (real hbrb_server, hbrb_convert and hbrb_client processes).
hbrb_add_gtest(hbrb_identity_restart_test
  SOURCES identity_restart_test.cc
  LIBS hbrb_io_lib hbrb_features_lib)
add_dependencies(hbrb_identity_restart_test hbrb_server hbrb_client hbrb_convert)

# The metrics endpoint scraped over HTTP, the access log, training job log
# lines and reflection of the health service, on in-process servers.
find_package(PkgConfig REQUIRED)
pkg_check_modules(HBRB_TEST_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
hbrb_add_gtest(hbrb_metrics_test
  SOURCES metrics_test.cc
  LIBS hbrb_server_lib PkgConfig::HBRB_TEST_HTTPLIB)
add_dependencies(hbrb_metrics_test hbrb_server)

# The README's Python recipe: stubs generated into the build folder, then
# examples/python/hbrb_info.py against a real hbrb_server process.
add_test(NAME python_example_info
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/python/example_test.py
          --server $<TARGET_FILE:hbrb_server>
          --proto-dir ${HBRB_PROTO_DIR}
          --example ${CMAKE_SOURCE_DIR}/examples/python/hbrb_info.py
          --stubs ${CMAKE_CURRENT_BINARY_DIR}/python_example_stubs)
set_tests_properties(python_example_info PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 120)
