# train: the top-down tree builder and its four clusterers, descriptor files.
hbrb_add_library(train
  SOURCES train.cc train_kernels.cc descriptor_file.cc
  PUBLIC hbrb_io_lib)
