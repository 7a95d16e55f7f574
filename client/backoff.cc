#include "client/backoff.h"

#include <algorithm>
#include <cmath>

namespace hybridmap::client {

Backoff::Backoff(const BackoffOptions& options, uint64_t seed) : options_(options), rng_(seed) {}

std::chrono::milliseconds Backoff::Next() {
  const double initial = static_cast<double>(options_.initial_backoff.count());
  const double max = static_cast<double>(options_.max_backoff.count());
  const double base =
      std::min(max, initial * std::pow(std::max(1.0, options_.multiplier), attempt_));
  if (base < max) ++attempt_;  // stop growing the exponent once capped
  const double jitter = std::clamp(options_.jitter, 0.0, 1.0);
  std::uniform_real_distribution<double> fraction(0.0, jitter);
  return std::chrono::milliseconds(
      static_cast<int64_t>(std::llround(base * (1.0 - fraction(rng_)))));
}

}  // namespace hybridmap::client
