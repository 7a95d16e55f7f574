#include "core/stats.h"

#include <gtest/gtest.h>

#include <vector>

namespace hybridmap::core {
namespace {

TEST(StatsTest, MedianOfOddAndEvenCountsAndOfNothing) {
  EXPECT_DOUBLE_EQ(Median({5.0, 1.0, 3.0}), 3.0);
  EXPECT_DOUBLE_EQ(Median({4.0, 1.0, 3.0, 2.0}), 2.5);
  EXPECT_DOUBLE_EQ(Median({7.0}), 7.0);
  EXPECT_DOUBLE_EQ(Median({}), 0.0);
  // Repeated values and an order that nth_element must rearrange.
  EXPECT_DOUBLE_EQ(Median({9.0, 9.0, 1.0, 1.0, 9.0, 1.0}), 5.0);
}

TEST(StatsTest, PercentileIsTheSortedValueAtFloorQn) {
  std::vector<double> v;
  for (int i = 100; i >= 1; --i) v.push_back(i);  // 1..100, reversed
  EXPECT_DOUBLE_EQ(Percentile(v, 0.0), 1.0);
  EXPECT_DOUBLE_EQ(Percentile(v, 0.5), 51.0);
  EXPECT_DOUBLE_EQ(Percentile(v, 0.99), 100.0);
  EXPECT_DOUBLE_EQ(Percentile(v, 1.0), 100.0);  // clamped to the last
  EXPECT_DOUBLE_EQ(Percentile(v, 1.5), 100.0);  // q clamped to [0, 1]
  EXPECT_DOUBLE_EQ(Percentile(v, -0.5), 1.0);
  EXPECT_DOUBLE_EQ(Percentile({}, 0.5), 0.0);
}

TEST(StatsTest, Mean) {
  EXPECT_DOUBLE_EQ(Mean({1.0, 2.0, 6.0}), 3.0);
  EXPECT_DOUBLE_EQ(Mean({}), 0.0);
}

}  // namespace
}  // namespace hybridmap::core
