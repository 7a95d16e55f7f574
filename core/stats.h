// Summary statistics of a sample, as reports, benches and tests print them. One copy for the
// whole tree (they used to be copied into each bench).
#ifndef HYBRIDMAP_CORE_STATS_H_
#define HYBRIDMAP_CORE_STATS_H_

#include <vector>

namespace hybridmap::core {

// The middle value of the sample (the mean of the two middle values for an even count); 0 for an
// empty sample.
double Median(std::vector<double> values);

// The sorted sample's value at index floor(q n) (clamped to the last): q = 0.99 gives the p99 of a
// latency sample. q in [0, 1]; 0 for an empty sample.
double Percentile(std::vector<double> values, double q);

// The arithmetic mean; 0 for an empty sample.
double Mean(const std::vector<double>& values);

}  // namespace hybridmap::core

#endif  // HYBRIDMAP_CORE_STATS_H_
