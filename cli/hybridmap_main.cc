// `hybridmap`: the command-line client of hybridmapd. Thin: builds the app, registers commands.
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "cli/cli_common.h"
#include "cli/commands.h"
#include "sim/sim_commands.h"
#include "web/web_command.h"

int main(int argc, char** argv) {
  spdlog::set_default_logger(spdlog::stderr_color_mt("hybridmap"));
  spdlog::set_pattern("%^%l%$: %v");

  CLI::App app{"hybridmap: command-line client of a hybridmapd server"};
  app.require_subcommand(1);
  bool verbose = false;
  app.add_flag("-v,--verbose", verbose, "log details to stderr")->each([](const std::string&) {
    spdlog::set_level(spdlog::level::debug);
  });
  hybridmap::cli::AddConnectionOptions(app);
  hybridmap::cli::AddMapCommands(app);
  hybridmap::cli::AddObjectsCommand(app);
  hybridmap::cli::AddUploadCommand(app);
  hybridmap::cli::AddEvalCommand(app);
  hybridmap::cli::AddQueryCommands(app);
  hybridmap::cli::AddLocalizeCommand(app);
  hybridmap::cli::AddRenderCommand(app);
  hybridmap::cli::AddAdminCommands(app);
  hybridmap::sim::AddSimulateCommand(app);
  hybridmap::sim::AddLibraryCommand(app);
  hybridmap::web::AddWebCommand(app);
  return hybridmap::cli::RunApp(app, argc, argv);
}
