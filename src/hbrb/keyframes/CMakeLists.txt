# keyframes: ORB-SLAM's keyframe database (docs/algorithms.md section 5): an
# inverted file of keyframes' bags of words answering loop and relocalisation
# candidate queries. Depends on core only (the scoring).
hbrb_add_library(keyframes
  SOURCES keyframe_database.cc keyframe_registry.cc
  PUBLIC hbrb_core_lib)
