// The simulator's commands for the `hybridmap` CLI:
//   hybridmap library build [--catalog PATH] [--out DIR]
//   hybridmap simulate --scene S --sensor lms200|sr4000 --out DIR [--seed N] [--stops N]
//                      [--frames N] ...
//   hybridmap simulate --server ADDR --robots N [--map ID] [--create-map] [--realtime] ...
// Each function adds one subcommand to `app`; the callbacks run the command and throw
// CLI::RuntimeError (exit code 1) with the error message when it fails.
#ifndef HYBRIDMAP_SIM_SIM_COMMANDS_H_
#define HYBRIDMAP_SIM_SIM_COMMANDS_H_

#include "CLI/CLI.hpp"

namespace hybridmap::sim {

void AddSimulateCommand(CLI::App& app);
void AddLibraryCommand(CLI::App& app);

}  // namespace hybridmap::sim

#endif  // HYBRIDMAP_SIM_SIM_COMMANDS_H_
