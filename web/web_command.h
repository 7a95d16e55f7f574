// `hybridmap web`: the web gateway and viewer (web/gateway.h) as a command of the CLI.
#ifndef HYBRIDMAP_WEB_WEB_COMMAND_H_
#define HYBRIDMAP_WEB_WEB_COMMAND_H_

#include <CLI/CLI.hpp>

namespace hybridmap::web {

// `web --server HOST:PORT --listen HOST:PORT [--port-file F] [--page DIR] [--node-modules DIR]`.
// Runs until SIGINT or SIGTERM.
void AddWebCommand(CLI::App& app);

}  // namespace hybridmap::web

#endif  // HYBRIDMAP_WEB_WEB_COMMAND_H_
