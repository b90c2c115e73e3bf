#include "hbrb/features/opencv.h"

#include <gtest/gtest.h>

#include "hbrb/util/error.h"
#include "test_support.h"

namespace hbrb {
namespace {

TEST(OpenCvAdapterTest, MatTransformEqualsRawBufferTransform) {
  const VocabularyPtr vocabulary =
      Vocabulary::FromSpec(testing::RandomTreeSpec(10, 3, 2, false, 5), "tree");
  std::vector<std::uint8_t> raw = testing::RandomDescriptors(300, 3);
  const cv::Mat mat(300, 32, CV_8UC1, raw.data());
  BowVector expected, bow;
  FeatureVector expected_fv, fv;
  vocabulary->Transform(raw.data(), 300, &expected, &expected_fv, 1);
  Transform(*vocabulary, mat, &bow, &fv, 1);
  EXPECT_EQ(bow, expected);
  EXPECT_EQ(fv, expected_fv);
  // A non-continuous view: every other row of a taller matrix.
  cv::Mat tall(600, 32, CV_8UC1, cv::Scalar(0));
  for (int r = 0; r < 300; ++r) mat.row(r).copyTo(tall.row(2 * r));
  cv::Mat strided(300, 32, CV_8UC1, tall.data, tall.step * 2);
  ASSERT_FALSE(strided.isContinuous());
  Transform(*vocabulary, strided, &bow, &fv, 1);
  EXPECT_EQ(bow, expected);
  EXPECT_EQ(fv, expected_fv);
}

TEST(OpenCvAdapterTest, WrongTypeOrWidthIsAnError) {
  const VocabularyPtr vocabulary = Vocabulary::FromSpec(testing::RandomTreeSpec(4, 2, 2), "tree");
  BowVector bow;
  EXPECT_THROW(Transform(*vocabulary, cv::Mat(5, 31, CV_8UC1, cv::Scalar(0)), &bow), Error);
  EXPECT_THROW(Transform(*vocabulary, cv::Mat(5, 32, CV_32FC1, cv::Scalar(0)), &bow), Error);
  EXPECT_THROW(Transform(*vocabulary, cv::Mat(5, 8, CV_32SC1, cv::Scalar(0)), &bow), Error);
  Transform(*vocabulary, cv::Mat(), &bow);
  EXPECT_TRUE(bow.empty());
}

}  // namespace
}  // namespace hbrb
