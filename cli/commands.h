// Registration of the `hybridmap` subcommands. Each function adds one command (group) to the app;
// its callback throws CLI::RuntimeError(exit code) on failure (see cli_common.h).
#ifndef HYBRIDMAP_CLI_COMMANDS_H_
#define HYBRIDMAP_CLI_COMMANDS_H_

#include <CLI/CLI.hpp>

namespace hybridmap::cli {

// `map create|list|info`.
void AddMapCommands(CLI::App& app);
// `objects MAP` (cli/hybrid_commands.cc).
void AddObjectsCommand(CLI::App& app);
// `upload DIR`.
void AddUploadCommand(CLI::App& app);
// `eval ate ESTIMATE TRUTH [--baseline B]`.
void AddEvalCommand(CLI::App& app);
// `tiles`, `diff`, `watch`, `grid` (query_commands.cc).
void AddQueryCommands(CLI::App& app);
// `localize --map M SCAN` (localize_command.cc).
void AddLocalizeCommand(CLI::App& app);
// `render` (render_command.cc).
void AddRenderCommand(CLI::App& app);

// `admin token create|list|revoke`, `admin audit` (admin_commands.cc).
void AddAdminCommands(CLI::App& app);
// --token, --tls-ca, --tls-cert, --tls-key on the top-level app, for every command.
void AddConnectionOptions(CLI::App& app);

}  // namespace hybridmap::cli

#endif  // HYBRIDMAP_CLI_COMMANDS_H_
