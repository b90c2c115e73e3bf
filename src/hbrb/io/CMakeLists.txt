# io: every vocabulary file format (native, ORB-SLAM text and binary, DBoW2/3
# YAML, FBoW, DBoW3 binary). zlib stays private (gzipped YAML).
hbrb_add_library(io
  SOURCES io.cc io_dbow3.cc io_fbow.cc io_orbslam_binary.cc io_orbslam_text.cc io_yaml.cc
  PUBLIC hbrb_core_lib
  PRIVATE ZLIB::ZLIB)
