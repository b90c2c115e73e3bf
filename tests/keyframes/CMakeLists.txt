# ORB-SLAM's keyframe database against a brute-force reference (keyframe_oracle.h).
hbrb_add_gtest(hbrb_keyframes_test SOURCES keyframe_database_test.cc LIBS hbrb_keyframes_lib)
