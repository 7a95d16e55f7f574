// `hybridmap objects`, `hybridmap map stats`, and the hybrid map fetch shared with
// `hybridmap map export` (cli/map_commands.cc).
#ifndef HYBRIDMAP_CLI_HYBRID_COMMANDS_H_
#define HYBRIDMAP_CLI_HYBRID_COMMANDS_H_

#include <CLI/CLI.hpp>
#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "client/client.h"
#include "client/hybrid_layers.h"
#include "core/hybrid_map.h"
#include "core/tile_key.h"

namespace hybridmap::cli {

using client::FetchedHybridMap;
using client::FetchHybridLayers;

// Reads the hybrid layers (structure, objects, meshes; clusters too when asked) of `map_id` at
// `version` (0: latest) through the Query service and decodes them (core/hybrid_codec.h).
absl::StatusOr<FetchedHybridMap> FetchHybridMap(client::Client& client, const std::string& map_id,
                                                int64_t version, bool with_clusters);
// Where library models are read from when a command needs their meshes: --models, else
// $HYBRIDMAP_MODELS, else the library found (core/data_dirs.h), else "models".
std::string DefaultModelsDir();

// `objects MAP [--version V] [--json]`.
void AddObjectsCommand(CLI::App& app);
// `map stats MAP [--version V] [--json]` (added under `map`).
void AddMapStatsCommand(CLI::App& map);

}  // namespace hybridmap::cli

#endif  // HYBRIDMAP_CLI_HYBRID_COMMANDS_H_
