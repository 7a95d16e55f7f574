// gtest glue for the simulated runs of mapping tests (header only: include from tests).
#ifndef HYBRIDMAP_MAPPING_TESTING_SIM_RUN_GTEST_H_
#define HYBRIDMAP_MAPPING_TESTING_SIM_RUN_GTEST_H_

#include <string>

#include "gtest/gtest.h"
#include "mapping/testing/sim_run.h"

namespace hybridmap::mapping::testing {

// CachedSimRun for a test: the run; or nullptr with *skip_reason set when the simulator or the
// scene is missing (the caller skips), or nullptr with a failure added when the simulation failed.
inline const SimRun* SimRunOrSkip(const std::string& default_simulator, const std::string& scene,
                                  const std::string& sensor, const std::string& extra_args,
                                  std::string* skip_reason) {
  absl::StatusOr<const SimRun*> run = CachedSimRun(default_simulator, scene, sensor, extra_args);
  if (absl::IsNotFound(run.status())) {
    *skip_reason = std::string(run.status().message());
    return nullptr;
  }
  if (!run.ok()) {
    ADD_FAILURE() << run.status();
    return nullptr;
  }
  return *run;
}

}  // namespace hybridmap::mapping::testing

#endif  // HYBRIDMAP_MAPPING_TESTING_SIM_RUN_GTEST_H_
