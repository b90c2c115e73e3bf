# The fleet on loopback: hbrb_server processes behind nginx with a generated
# configuration (tests/support/fleet.h), driven by the client library.
hbrb_add_gtest(hbrb_fleet_test SOURCES fleet_test.cc LIBS hbrb_client_lib hbrb_io_lib)
add_dependencies(hbrb_fleet_test hbrb_server)
