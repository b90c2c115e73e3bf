# place: the place index (inverted file) and its snapshots, the write-ahead
# log, and the store that owns the write path.
hbrb_add_library(place
  SOURCES place_index.cc record_log.cc place_store.cc
  PUBLIC hbrb_io_lib
  PRIVATE ZLIB::ZLIB)
