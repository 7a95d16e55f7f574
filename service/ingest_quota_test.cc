#include "service/ingest_quota.h"

#include <gtest/gtest.h>

#include <string>

namespace hybridmap::service {
namespace {

constexpr int64_t kMs = kNsPerMs;
constexpr int64_t kHour = kIngestWindowBucketNs;

// Quotas over a clock the test sets.
struct Clocked {
  explicit Clocked(IngestQuotaOptions options) : quotas(options, [this] { return now_ns; }) {}
  // The retry hint of a refused scan; -1 when it passed.
  int64_t Refused(const std::string& token, int64_t bytes) {
    int64_t retry_ms = 0;
    absl::StatusOr<ScanCharge> charge = quotas.Admit(token, bytes, &retry_ms);
    if (charge.ok()) {
      EXPECT_EQ(retry_ms, 0);
      return -1;
    }
    EXPECT_EQ(charge.status().code(), absl::StatusCode::kResourceExhausted);
    message = std::string(charge.status().message());
    return retry_ms;
  }
  int64_t now_ns = 1'000 * kHour;
  IngestQuotas quotas;
  std::string message;
};

TEST(TokenBucketTest, ABurstPassesThenOneScanPerInterval) {
  TokenBucket bucket(5.0, 2);  // one every 200 ms, two at once
  EXPECT_EQ(bucket.WaitNs(0), 0);
  bucket.Take(0);
  EXPECT_EQ(bucket.WaitNs(0), 0);
  bucket.Take(0);
  EXPECT_EQ(bucket.WaitNs(0), 200 * kMs);
  EXPECT_EQ(bucket.WaitNs(150 * kMs), 50 * kMs);
  EXPECT_EQ(bucket.WaitNs(200 * kMs), 0);
  bucket.Take(200 * kMs);
  EXPECT_EQ(bucket.WaitNs(200 * kMs), 200 * kMs);
  // Idle for long: full again, never more than the burst.
  EXPECT_EQ(bucket.WaitNs(10'000 * kMs), 0);
  bucket.Take(10'000 * kMs);
  bucket.Take(10'000 * kMs);
  EXPECT_EQ(bucket.WaitNs(10'000 * kMs), 200 * kMs);
}

TEST(TokenBucketTest, ARateOfZeroNeverWaits) {
  TokenBucket bucket(0.0, 1);
  for (int i = 0; i < 1000; ++i) bucket.Take(0);
  EXPECT_EQ(bucket.WaitNs(0), 0);
}

TEST(DailyByteWindowTest, BytesWaitUntilTheOldestHoursLeaveTheWindow) {
  DailyByteWindow window(1000);
  const int64_t hour10 = window.Charge(600, 10 * kHour + 30 * 60'000 * kMs);
  EXPECT_EQ(hour10, 10);
  EXPECT_EQ(window.Charge(300, 11 * kHour + 15 * 60'000 * kMs), 11);
  const int64_t noon = 12 * kHour;
  EXPECT_EQ(window.Used(noon), 900);
  EXPECT_EQ(window.WaitNs(100, noon), 0);
  // 200 more: 100 over; hour 10's 600 bytes leave the window 24 h after hour 10 began.
  EXPECT_EQ(window.WaitNs(200, noon), 22 * kHour);
  // 800 more: 700 over; hour 10 frees 600, hour 11 the rest.
  EXPECT_EQ(window.WaitNs(800, noon), 23 * kHour);
  EXPECT_EQ(window.WaitNs(1001, noon), -1);  // more than a whole day's limit
  EXPECT_EQ(window.WaitNs(200, 34 * kHour - 1), 1);
  EXPECT_EQ(window.WaitNs(200, 34 * kHour), 0);
  EXPECT_EQ(window.Used(34 * kHour), 300);
  window.Refund(1000, 11);  // at most what the hour holds
  EXPECT_EQ(window.Used(34 * kHour), 0);
}

TEST(IngestQuotasTest, TheScanRateRefusesWithTheExactWaitAndNamesItsOption) {
  Clocked c({/*max_scans_per_second=*/4.0, /*scan_burst=*/3, /*max_bytes_per_day=*/0});
  for (int i = 0; i < 3; ++i) EXPECT_EQ(c.Refused("t1", 100), -1) << i;
  EXPECT_EQ(c.Refused("t1", 100), 250);
  EXPECT_EQ(
      c.message,
      "token t1 is over its rate of 4 scans/s in bursts of 3 (max_scans_per_second_per_token, "
      "max_scan_burst_per_token); retry in 250 ms");
  EXPECT_EQ(c.Refused("t2", 100), -1);  // another token is not held by it
  c.now_ns += 249 * kMs + 1;
  EXPECT_EQ(c.Refused("t1", 100), 1);  // rounded up to whole ms
  c.now_ns += 1 * kMs;
  EXPECT_EQ(c.Refused("t1", 100), -1);
  EXPECT_EQ(c.Refused("t1", 100), 250);
}

TEST(IngestQuotasTest, TheBurstDefaultsToOneSecondOfTheRate) {
  Clocked c({/*max_scans_per_second=*/2.5, /*scan_burst=*/0, /*max_bytes_per_day=*/0});
  for (int i = 0; i < 3; ++i) EXPECT_EQ(c.Refused("t", 1), -1) << i;
  EXPECT_EQ(c.Refused("t", 1), 400);
  Clocked slow({/*max_scans_per_second=*/0.5, /*scan_burst=*/0, /*max_bytes_per_day=*/0});
  EXPECT_EQ(slow.Refused("t", 1), -1);
  EXPECT_EQ(slow.Refused("t", 1), 2000);
}

TEST(IngestQuotasTest, TheDailyBytesRefuseUntilEnoughLeaveTheWindow) {
  Clocked c({/*max_scans_per_second=*/0, /*scan_burst=*/0, /*max_bytes_per_day=*/1000});
  c.now_ns = 100 * kHour + 45 * 60'000 * kMs;  // 15 min before hour 101
  EXPECT_EQ(c.Refused("t", 700), -1);
  c.now_ns += 30 * 60'000 * kMs;  // hour 101
  EXPECT_EQ(c.Refused("t", 300), -1);
  // Full. The 700 bytes of hour 100 leave at hour 124: 22 h 45 min from now.
  const int64_t wait_ms = 22 * 3'600'000 + 45 * 60'000;
  EXPECT_EQ(c.Refused("t", 1), wait_ms);
  EXPECT_EQ(c.message,
            "token t has uploaded 1000 payload bytes in the last 24 h of its 1000 a day "
            "(max_ingest_bytes_per_day_per_token); this scan's 1 bytes fit once the "
            "oldest of them leave the window: retry in 81900000 ms (about 23 h)");
  EXPECT_EQ(c.Refused("other", 1000), -1);
  c.now_ns += wait_ms * kMs - 1;
  EXPECT_EQ(c.Refused("t", 1), 1);
  c.now_ns += 1;
  EXPECT_EQ(c.Refused("t", 700), -1);
  EXPECT_EQ(c.Refused("t", 1), 3'600'000);  // hour 101's 300 bytes leave an hour later
}

TEST(IngestQuotasTest, AScanOverTheWholeDayHasNoRetryHint) {
  Clocked c({/*max_scans_per_second=*/0, /*scan_burst=*/0, /*max_bytes_per_day=*/1000});
  EXPECT_EQ(c.Refused("t", 1001), 0);
  EXPECT_EQ(c.message,
            "a scan of 1001 payload bytes is more than the whole 1000 bytes a day of token t "
            "(max_ingest_bytes_per_day_per_token): it cannot be uploaded with this token until an "
            "admin raises the limit");
}

TEST(IngestQuotasTest, ARefusalTakesNothingAndARefundGivesTheBytesBack) {
  Clocked c({/*max_scans_per_second=*/1.0, /*scan_burst=*/2, /*max_bytes_per_day=*/1000});
  int64_t retry_ms = 0;
  absl::StatusOr<ScanCharge> first = c.quotas.Admit("t", 900, &retry_ms);
  ASSERT_TRUE(first.ok());
  EXPECT_EQ(first->bytes, 900);
  EXPECT_GT(c.Refused("t", 200), 0);    // the bytes: the scan's place in the rate is not taken
  c.quotas.Refund("t", *first);         // not stored after all
  EXPECT_EQ(c.Refused("t", 1000), -1);  // the second place of the burst
  EXPECT_EQ(c.Refused("t", 1), 1000);   // the rate now; the bytes are not counted on a refusal
  c.now_ns += 1000 * kMs;
  EXPECT_GT(c.Refused("t", 1), 1000);  // the day is full with the 1000
}

TEST(IngestQuotasTest, NoLimitsAdmitEverythingAndCountNothing) {
  Clocked c({});
  EXPECT_FALSE(c.quotas.limited());
  for (int i = 0; i < 100; ++i) EXPECT_EQ(c.Refused("t", int64_t{1} << 40), -1);
}

}  // namespace
}  // namespace hybridmap::service
