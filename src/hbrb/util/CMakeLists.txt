# util: errors, aligned buffers, byte codec, files, CRC-32C, thread pool, image
# listing, SIMD level, limits. Depends on the C++ library only.
hbrb_add_library(util
  SOURCES crc32c.cc error.cc files.cc image_list.cc simd.cc thread_pool.cc
  PUBLIC Threads::Threads)
