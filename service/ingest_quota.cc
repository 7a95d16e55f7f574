#include "service/ingest_quota.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace hybridmap::service {
namespace {

constexpr double kNsPerSecond = 1e9;
constexpr int64_t kMsPerMinute = 60'000;
constexpr int64_t kMsPerHour = 3'600'000;

int64_t HourOf(int64_t now_ns) {
  // Floor, also before the epoch (a clock set wrong).
  return now_ns >= 0 ? now_ns / kIngestWindowBucketNs
                     : -((-now_ns + kIngestWindowBucketNs - 1) / kIngestWindowBucketNs);
}

int64_t CeilMs(int64_t ns) { return (ns + kNsPerMs - 1) / kNsPerMs; }

// "retry in 200 ms", "retry in 600000 ms (about 10 min)", "retry in 81900000 ms (about 23 h)".
std::string RetryIn(int64_t ms) {
  if (ms < kMsPerMinute) return absl::StrCat("retry in ", ms, " ms");
  if (ms < 2 * kMsPerHour) {
    return absl::StrCat("retry in ", ms, " ms (about ", (ms + kMsPerMinute - 1) / kMsPerMinute,
                        " min)");
  }
  return absl::StrCat("retry in ", ms, " ms (about ", (ms + kMsPerHour - 1) / kMsPerHour, " h)");
}

int BurstOf(const IngestQuotaOptions& options) {
  if (options.scan_burst > 0) return options.scan_burst;
  return std::max(1, static_cast<int>(std::ceil(options.max_scans_per_second)));
}

}  // namespace

TokenBucket::TokenBucket(double rate_per_s, int burst)
    : interval_ns_(rate_per_s > 0 ? std::llround(kNsPerSecond / rate_per_s) : 0),
      tolerance_ns_(interval_ns_ * std::max(0, burst - 1)) {}

int64_t TokenBucket::WaitNs(int64_t now_ns) const {
  return std::max<int64_t>(0, next_ns_ - tolerance_ns_ - now_ns);
}

void TokenBucket::Take(int64_t now_ns) { next_ns_ = std::max(next_ns_, now_ns) + interval_ns_; }

void DailyByteWindow::Drop(int64_t now_ns) {
  const int64_t oldest = HourOf(now_ns) - kIngestWindowBuckets + 1;
  bytes_by_hour_.erase(bytes_by_hour_.begin(), bytes_by_hour_.lower_bound(oldest));
}

int64_t DailyByteWindow::Used(int64_t now_ns) {
  Drop(now_ns);
  int64_t used = 0;
  for (const auto& [hour, bytes] : bytes_by_hour_) used += bytes;
  return used;
}

int64_t DailyByteWindow::WaitNs(int64_t bytes, int64_t now_ns) {
  if (limit_bytes_ <= 0) return 0;
  if (bytes > limit_bytes_) return -1;
  const int64_t excess = Used(now_ns) + bytes - limit_bytes_;
  if (excess <= 0) return 0;
  int64_t freed = 0;
  for (const auto& [hour, charged] : bytes_by_hour_) {
    freed += charged;
    if (freed >= excess) return (hour + kIngestWindowBuckets) * kIngestWindowBucketNs - now_ns;
  }
  return -1;  // not reached: bytes <= limit_bytes_
}

int64_t DailyByteWindow::Charge(int64_t bytes, int64_t now_ns) {
  const int64_t hour = HourOf(now_ns);
  if (limit_bytes_ > 0 && bytes > 0) bytes_by_hour_[hour] += bytes;
  return hour;
}

void DailyByteWindow::Refund(int64_t bytes, int64_t hour) {
  auto it = bytes_by_hour_.find(hour);
  if (it == bytes_by_hour_.end()) return;
  it->second -= std::min(bytes, it->second);
  if (it->second == 0) bytes_by_hour_.erase(it);
}

IngestQuotas::IngestQuotas(IngestQuotaOptions options, std::function<int64_t()> now_ns)
    : options_(options), burst_(BurstOf(options)), now_ns_(std::move(now_ns)) {}

IngestQuotas::TokenState& IngestQuotas::StateOf(const std::string& token_id) {
  auto it = tokens_.find(token_id);
  if (it == tokens_.end()) {
    it = tokens_
             .emplace(token_id, TokenState{TokenBucket(options_.max_scans_per_second, burst_),
                                           DailyByteWindow(options_.max_bytes_per_day)})
             .first;
  }
  return it->second;
}

absl::StatusOr<ScanCharge> IngestQuotas::Admit(const std::string& token_id, int64_t payload_bytes,
                                               int64_t* retry_after_ms) {
  *retry_after_ms = 0;
  if (!limited()) return ScanCharge{};
  const int64_t now_ns = now_ns_();
  absl::MutexLock lock(&mu_);
  TokenState& state = StateOf(token_id);
  if (const int64_t wait = state.scans.WaitNs(now_ns); wait > 0) {
    *retry_after_ms = CeilMs(wait);
    return absl::ResourceExhaustedError(absl::StrCat(
        "token ", token_id, " is over its rate of ", options_.max_scans_per_second,
        " scans/s in bursts of ", burst_,
        " (max_scans_per_second_per_token, max_scan_burst_per_token); ", RetryIn(*retry_after_ms)));
  }
  const int64_t limit = options_.max_bytes_per_day;
  if (const int64_t wait = state.bytes.WaitNs(payload_bytes, now_ns); wait < 0) {
    return absl::ResourceExhaustedError(absl::StrCat(
        "a scan of ", payload_bytes, " payload bytes is more than the whole ", limit,
        " bytes a day of token ", token_id,
        " (max_ingest_bytes_per_day_per_token): it cannot be uploaded with this token until an "
        "admin raises the limit"));
  } else if (wait > 0) {
    *retry_after_ms = CeilMs(wait);
    return absl::ResourceExhaustedError(absl::StrCat(
        "token ", token_id, " has uploaded ", state.bytes.Used(now_ns),
        " payload bytes in the last 24 h of its ", limit,
        " a day (max_ingest_bytes_per_day_per_token); this scan's ", payload_bytes,
        " bytes fit once the oldest of them leave the window: ", RetryIn(*retry_after_ms)));
  }
  state.scans.Take(now_ns);
  return ScanCharge{payload_bytes, state.bytes.Charge(payload_bytes, now_ns)};
}

void IngestQuotas::Refund(const std::string& token_id, const ScanCharge& charge) {
  if (charge.bytes <= 0) return;
  absl::MutexLock lock(&mu_);
  auto it = tokens_.find(token_id);
  if (it != tokens_.end()) it->second.bytes.Refund(charge.bytes, charge.hour);
}

}  // namespace hybridmap::service
