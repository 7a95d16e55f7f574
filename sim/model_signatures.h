// VFH view signatures of the library models (`<id>.vfh` beside `<id>.ply`), computed at library
// build time by the hybrid pass's own signature code (mapping/hybrid/pass.h) so that
// recognition compares like with like. Kept out of hybridmap_sim, which has no PCL.
#ifndef HYBRIDMAP_SIM_MODEL_SIGNATURES_H_
#define HYBRIDMAP_SIM_MODEL_SIGNATURES_H_

#include <string>

#include "absl/status/statusor.h"

namespace hybridmap::sim {

// Writes `<out_dir>/<path>.vfh` for every library model of `<models_dir>/library.json` (meshes
// read from models_dir). Deterministic: the same meshes give the same bytes. Returns how many
// files were written.
absl::StatusOr<int> WriteLibrarySignatures(const std::string& models_dir,
                                           const std::string& out_dir);

}  // namespace hybridmap::sim

#endif  // HYBRIDMAP_SIM_MODEL_SIGNATURES_H_
