// Where hybridmap's shared data is found: the furniture model library, the simulator's scenes and
// the web viewer's page and npm packages.
//
// Programs find them without flags, in this order:
//   1. $HYBRIDMAP_DATA_DIR (a directory holding models/ and sim/scenes/, as installed);
//   2. the source tree, when the running program lives in the build tree it was built in
//      (models/ and sim/scenes/ of the source tree);
//   3. <directory of the program>/<bin → data>, i.e. PREFIX/share/hybridmap of a relocated install;
//   4. the data directory compiled in (CMAKE_INSTALL_FULL_DATADIR/hybridmap, `cmake --install`).
// The first candidate that holds the asked-for entry wins; none: an empty string.
// No state, no caching: each call looks again (a few stat calls).
#ifndef HYBRIDMAP_CORE_DATA_DIRS_H_
#define HYBRIDMAP_CORE_DATA_DIRS_H_

#include <string>
#include <vector>

namespace hybridmap::core {

inline constexpr char kDataDirEnvVar[] = "HYBRIDMAP_DATA_DIR";

// The model library: a directory with library.json. Empty when none is found.
std::string FindModelsDir();
// The scenes directory (lab.json, ...). Empty when none is found.
std::string FindScenesDir();
// The web viewer's page (index.html, viewer.js) and the npm packages it loads (three, draco3d).
std::string FindWebPageDir();
std::string FindNodeModulesDir();
// The places FindModelsDir / FindScenesDir looked, in order, for messages ("looked in ...").
std::vector<std::string> ModelsDirCandidates();
std::vector<std::string> ScenesDirCandidates();

}  // namespace hybridmap::core

#endif  // HYBRIDMAP_CORE_DATA_DIRS_H_
