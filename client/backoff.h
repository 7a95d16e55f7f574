// Exponential backoff with jitter for retrying UNAVAILABLE servers.
//
// Delay n (0-based) is base_n = min(max_backoff, initial_backoff * multiplier^n), shortened by a
// random fraction of at most `jitter`: the delay always lies in [base_n * (1 - jitter), base_n],
// so it never exceeds max_backoff. Not thread-safe; one Backoff per retry loop.
#ifndef HYBRIDMAP_CLIENT_BACKOFF_H_
#define HYBRIDMAP_CLIENT_BACKOFF_H_

#include <chrono>
#include <cstdint>
#include <random>

namespace hybridmap::client {

inline constexpr std::chrono::milliseconds kDefaultInitialBackoff{100};
inline constexpr std::chrono::milliseconds kDefaultMaxBackoff{5'000};
inline constexpr double kDefaultBackoffMultiplier = 2.0;
inline constexpr double kDefaultBackoffJitter = 0.2;
// An upload gives up after this long without an acknowledged scan.
inline constexpr std::chrono::milliseconds kDefaultGiveUpWithoutProgress{60'000};

struct BackoffOptions {
  std::chrono::milliseconds initial_backoff = kDefaultInitialBackoff;
  std::chrono::milliseconds max_backoff = kDefaultMaxBackoff;
  double multiplier = kDefaultBackoffMultiplier;  // >= 1
  double jitter = kDefaultBackoffJitter;          // 0..1
};

class Backoff {
 public:
  explicit Backoff(const BackoffOptions& options, uint64_t seed = std::random_device{}());

  // The next delay; advances the schedule.
  std::chrono::milliseconds Next();
  // Back to initial_backoff (call after progress).
  void Reset() { attempt_ = 0; }
  int attempt() const { return attempt_; }

 private:
  const BackoffOptions options_;
  std::mt19937_64 rng_;
  int attempt_ = 0;
};

}  // namespace hybridmap::client

#endif  // HYBRIDMAP_CLIENT_BACKOFF_H_
