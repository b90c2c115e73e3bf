# place: the place database (inverted index), its snapshots, the write-ahead
# log and the durable store.
hbrb_add_library(place
  SOURCES database.cc record_log.cc durable_database.cc
  PUBLIC hbrb_io_lib
  PRIVATE ZLIB::ZLIB)
