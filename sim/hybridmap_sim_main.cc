// hybridmap-sim: the simulator's commands on their own (the `hybridmap` CLI has the same ones).
#include "CLI/CLI.hpp"
#include "sim/sim_commands.h"

int main(int argc, char** argv) {
  CLI::App app{"hybridmap simulator: simulated lab, sensors, robots; furniture library"};
  app.require_subcommand(1);
  hybridmap::sim::AddSimulateCommand(app);
  hybridmap::sim::AddLibraryCommand(app);
  CLI11_PARSE(app, argc, argv);
  return 0;
}
