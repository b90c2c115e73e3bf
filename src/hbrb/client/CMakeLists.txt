# hbrb_client_lib: the C++ client of the service; hbrb_client: its command line.
# client.h is C++20 (library types); connection.h, dbow2_compat.h,
# keyframe_database_client.h and ../dbow2_compat.h are the C++11 public API
# (pimpl over client.h) that SLAM systems include.
hbrb_add_library(client
  SOURCES client.cc images.cc connection.cc dbow2_compat.cc keyframe_database_client.cc
  PUBLIC hbrb_rpc_lib hbrb_features_lib hbrb_keyframes_lib gRPC::grpc++)

# The command line is parsed by CLI11 (header-only).
find_package(CLI11 CONFIG REQUIRED)
add_executable(hbrb_client main.cc)
target_link_libraries(hbrb_client PRIVATE hbrb_client_lib hbrb_loops_lib hbrb_train_lib
                      hbrb_warnings CLI11::CLI11)
target_compile_definitions(hbrb_client PRIVATE HBRB_VERSION="${PROJECT_VERSION}")
install(TARGETS hbrb_client RUNTIME DESTINATION bin)

# The example robot (examples/): C++11, the public API and OpenCV only.
add_executable(hbrb_orbslam_robot examples/orbslam_robot.cc)
set_target_properties(hbrb_orbslam_robot PROPERTIES CXX_STANDARD 11)
target_link_libraries(hbrb_orbslam_robot PRIVATE hbrb_client_lib hbrb_warnings opencv_core
                      opencv_imgcodecs opencv_features2d opencv_calib3d)
