#include "client/backoff.h"

#include "gtest/gtest.h"

namespace hybridmap::client {
namespace {

using std::chrono::milliseconds;

TEST(BackoffTest, DefaultScheduleGrowsAndStaysWithinBounds) {
  Backoff backoff(BackoffOptions{}, /*seed=*/1);
  double base = kDefaultInitialBackoff.count();
  for (int i = 0; i < 30; ++i) {
    const milliseconds delay = backoff.Next();
    const double expected = std::min<double>(base, kDefaultMaxBackoff.count());
    EXPECT_LE(delay.count(), expected + 0.5) << "attempt " << i;
    EXPECT_GE(delay.count(), expected * (1.0 - kDefaultBackoffJitter) - 0.5) << "attempt " << i;
    EXPECT_LE(delay, kDefaultMaxBackoff);
    base *= kDefaultBackoffMultiplier;
  }
}

TEST(BackoffTest, ResetStartsOver) {
  Backoff backoff(BackoffOptions{milliseconds(10), milliseconds(1000), 2.0, 0.0}, 1);
  EXPECT_EQ(backoff.Next(), milliseconds(10));
  EXPECT_EQ(backoff.Next(), milliseconds(20));
  EXPECT_EQ(backoff.Next(), milliseconds(40));
  backoff.Reset();
  EXPECT_EQ(backoff.Next(), milliseconds(10));
}

TEST(BackoffTest, CapsAtMaxWithoutJitter) {
  Backoff backoff(BackoffOptions{milliseconds(100), milliseconds(5000), 2.0, 0.0}, 1);
  milliseconds last{0};
  for (int i = 0; i < 100; ++i) last = backoff.Next();
  EXPECT_EQ(last, milliseconds(5000));
}

TEST(BackoffTest, JitterVariesDelays) {
  Backoff backoff(BackoffOptions{milliseconds(1000), milliseconds(1000), 2.0, 0.5}, 3);
  milliseconds min{100000}, max{0};
  for (int i = 0; i < 200; ++i) {
    const milliseconds d = backoff.Next();
    min = std::min(min, d);
    max = std::max(max, d);
  }
  EXPECT_GE(min, milliseconds(500));
  EXPECT_LE(max, milliseconds(1000));
  EXPECT_LT(min, milliseconds(600));
  EXPECT_GT(max, milliseconds(900));
}

}  // namespace
}  // namespace hybridmap::client
