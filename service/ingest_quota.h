// Per-token ingest quotas (docs/security.md, "Quotas"): scans per second, a token bucket, and
// payload bytes per day, a 24 h window sliding by the hour. Both are checked as a scan's header
// arrives, before any of its bytes are read, so a refused scan leaves nothing stored.
//
// In memory only: a restart of hybridmapd gives every token a full bucket and an empty day.
//
// Thread safety: every method may be called from any thread at once (one mutex).
#ifndef HYBRIDMAP_SERVICE_INGEST_QUOTA_H_
#define HYBRIDMAP_SERVICE_INGEST_QUOTA_H_

#include <cstdint>
#include <functional>
#include <map>
#include <string>

#include "absl/base/thread_annotations.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"

namespace hybridmap::service {

inline constexpr int64_t kNsPerMs = 1'000'000;
// The bytes-per-day window: 24 buckets of one hour; a bucket leaves the window 24 h after its
// hour began.
inline constexpr int64_t kIngestWindowBucketNs = 3'600'000'000'000;
inline constexpr int64_t kIngestWindowBuckets = 24;

// A token bucket as a theoretical arrival time (GCRA), in integer nanoseconds: `burst` scans
// at once when full, then one every interval (1 s / rate). Full at first. Not thread-safe.
class TokenBucket {
 public:
  // rate_per_s <= 0: no limit (never a wait); burst >= 1.
  TokenBucket(double rate_per_s, int burst);
  // Nanoseconds until a scan may pass (0: now). Nothing is taken.
  int64_t WaitNs(int64_t now_ns) const;
  // Takes one scan's place; only after WaitNs(now_ns) returned 0.
  void Take(int64_t now_ns);

 private:
  int64_t interval_ns_;
  int64_t tolerance_ns_;  // (burst - 1) intervals
  int64_t next_ns_ = 0;   // the theoretical arrival time of the next scan
};

// Bytes within the last 24 hourly buckets (the current one included). Not thread-safe.
class DailyByteWindow {
 public:
  // limit_bytes <= 0: no limit (never a wait, nothing counted).
  explicit DailyByteWindow(int64_t limit_bytes) : limit_bytes_(limit_bytes) {}
  // What `bytes` more must wait: 0 when they fit now, the nanoseconds until enough of the oldest
  // buckets have left the window, or -1 when they exceed the whole limit (no wait helps).
  int64_t WaitNs(int64_t bytes, int64_t now_ns);
  // Counts `bytes` in the bucket of `now_ns`; returns that bucket (the hour since the epoch).
  int64_t Charge(int64_t bytes, int64_t now_ns);
  // Takes back `bytes` charged to bucket `hour` (nothing once it left the window).
  void Refund(int64_t bytes, int64_t hour);
  int64_t Used(int64_t now_ns);
  int64_t limit_bytes() const { return limit_bytes_; }

 private:
  void Drop(int64_t now_ns);  // the buckets outside the window

  const int64_t limit_bytes_;
  std::map<int64_t, int64_t> bytes_by_hour_;
};

struct IngestQuotaOptions {
  double max_scans_per_second = 0.0;  // 0: no limit
  int scan_burst = 0;                 // 0: one second's worth (the rate rounded up, at least 1)
  int64_t max_bytes_per_day = 0;      // 0: no limit
};

// What Admit counted for one scan, given back by Refund when the scan is not stored.
struct ScanCharge {
  int64_t bytes = 0;
  int64_t hour = 0;
};

class IngestQuotas {
 public:
  // `now_ns`: the wall clock (ns since the epoch); tests inject their own.
  IngestQuotas(IngestQuotaOptions options, std::function<int64_t()> now_ns);

  bool limited() const {
    return options_.max_scans_per_second > 0 || options_.max_bytes_per_day > 0;
  }

  // One scan of `payload_bytes` by token `token_id`: the charge when both quotas let it pass
  // (then both are taken), else RESOURCE_EXHAUSTED naming the quota, its value and its option,
  // nothing taken, and *retry_after_ms the wait until it would pass (0: no wait helps, the scan
  // alone is more than a day's budget). The rate is checked first.
  absl::StatusOr<ScanCharge> Admit(const std::string& token_id, int64_t payload_bytes,
                                   int64_t* retry_after_ms);
  // Gives back a charge of a scan that was not newly stored (refused later, a duplicate, the
  // stream broke): only stored bytes count. The scan's place in the rate stays taken.
  void Refund(const std::string& token_id, const ScanCharge& charge);

 private:
  struct TokenState {
    TokenBucket scans;
    DailyByteWindow bytes;
  };
  TokenState& StateOf(const std::string& token_id) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  const IngestQuotaOptions options_;
  const int burst_;
  const std::function<int64_t()> now_ns_;
  absl::Mutex mu_;
  std::map<std::string, TokenState> tokens_ ABSL_GUARDED_BY(mu_);
};

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_INGEST_QUOTA_H_
