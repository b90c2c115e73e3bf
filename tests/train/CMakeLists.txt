hbrb_add_gtest(hbrb_train_test SOURCES train_test.cc features_test.cc evaluate_test.cc)
