#include "core/data_dirs.h"

#include <cstdlib>
#include <filesystem>
#include <string>
#include <system_error>
#include <vector>

// Set by core/CMakeLists.txt for this file only.
#ifndef HYBRIDMAP_DATA_SOURCE_DIR
#error "HYBRIDMAP_DATA_SOURCE_DIR must be defined"
#endif

namespace hybridmap::core {
namespace {

namespace fs = std::filesystem;

// Where the installed data lives relative to the source tree's layout.
struct Layout {
  const char* source_subdir;     // in the source tree
  const char* installed_subdir;  // under a data dir (share/hybridmap)
  const char* marker;            // a file the directory must hold ("" : any directory)
};

constexpr Layout kModels{"models", "models", "library.json"};
// (installed as in the source tree: the scenes name their models as ../../models)
constexpr Layout kScenes{"sim/scenes", "sim/scenes", "lab.json"};
constexpr Layout kWebPage{"web/page", "web/page", "index.html"};
// The viewer's npm packages (three, draco3d): tools/node_modules of `npm ci --prefix tools`.
constexpr Layout kNodeModules{"tools/node_modules", "web/node_modules", "three/package.json"};

// The running program's path (empty when /proc is not mounted).
fs::path SelfExe() {
  std::error_code ec;
  fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  return ec ? fs::path() : exe;
}

// True when `path` lies under `dir` (both absolute, lexically normal).
bool IsUnder(const fs::path& path, const fs::path& dir) {
  const fs::path rel = path.lexically_normal().lexically_relative(dir.lexically_normal());
  return !rel.empty() && *rel.begin() != "..";
}

std::vector<std::string> Candidates(const Layout& layout) {
  std::vector<std::string> out;
  const char* env = std::getenv(kDataDirEnvVar);
  if (env != nullptr && *env != '\0') out.push_back((fs::path(env) / layout.installed_subdir));
  const fs::path exe = SelfExe();
  if (!exe.empty() && IsUnder(exe, HYBRIDMAP_DATA_BINARY_DIR)) {
    out.push_back(fs::path(HYBRIDMAP_DATA_SOURCE_DIR) / layout.source_subdir);
  }
  if (!exe.empty()) {
    out.push_back((exe.parent_path() / HYBRIDMAP_DATA_BIN_TO_DATA / layout.installed_subdir)
                      .lexically_normal());
  }
  out.push_back(fs::path(HYBRIDMAP_DATA_INSTALL_DIR) / layout.installed_subdir);
  return out;
}

std::string Find(const Layout& layout) {
  for (const std::string& dir : Candidates(layout)) {
    std::error_code ec;
    if (fs::is_regular_file(fs::path(dir) / layout.marker, ec)) return dir;
  }
  return std::string();
}

}  // namespace

std::string FindModelsDir() { return Find(kModels); }
std::string FindScenesDir() { return Find(kScenes); }
std::string FindWebPageDir() { return Find(kWebPage); }
std::string FindNodeModulesDir() { return Find(kNodeModules); }
std::vector<std::string> ModelsDirCandidates() { return Candidates(kModels); }
std::vector<std::string> ScenesDirCandidates() { return Candidates(kScenes); }

}  // namespace hybridmap::core
