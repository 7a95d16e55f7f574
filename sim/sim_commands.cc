#include "sim/sim_commands.h"

#include <memory>
#include <string>

#include "sim/furniture_catalog.h"
#include "sim/model_library.h"
#include "spdlog/spdlog.h"

namespace hybridmap::sim {

void AddLibraryCommand(CLI::App& app) {
  CLI::App* library = app.add_subcommand("library", "The furniture library");
  library->require_subcommand(1);
  CLI::App* build = library->add_subcommand(
      "build", "Generate the furniture library (and distractors) from a Sweet Home 3D catalog");
  auto options = std::make_shared<LibraryBuildOptions>();
  options->catalog_path = kDefaultCatalogPath;
  options->out_dir = "models";
  build->add_option("--catalog", options->catalog_path, "Sweet Home 3D catalog (.sh3f)")
      ->capture_default_str();
  build->add_option("--out", options->out_dir, "output directory")->capture_default_str();
  build->callback([options] {
    absl::StatusOr<std::vector<ModelInfo>> models = BuildLibrary(*options);
    if (!models.ok()) throw CLI::RuntimeError(std::string(models.status().message()), 1);
    size_t in_library = 0;
    for (const ModelInfo& m : *models) in_library += m.in_library ? 1 : 0;
    spdlog::info("wrote {} library models and {} distractors to {}", in_library,
                 models->size() - in_library, options->out_dir);
  });
}

void AddSimulateCommand(CLI::App& app) {
  app.add_subcommand("simulate", "Simulate a robot run in a scene (not yet)");
}

}  // namespace hybridmap::sim
