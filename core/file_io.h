// Whole-file reads and writes, for the few places that move a file's bytes as one string (model
// meshes, token files, exports, the replica's parts). One copy for the tree.
#ifndef HYBRIDMAP_CORE_FILE_IO_H_
#define HYBRIDMAP_CORE_FILE_IO_H_

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace hybridmap::core {

// The file's bytes. NOT_FOUND naming the path when it cannot be opened; DATA_LOSS naming it when
// reading fails part way.
absl::StatusOr<std::string> ReadFile(const std::string& path);

// Replaces the file's contents with `bytes` (not atomically: write a temporary and rename it where
// a reader may look at once). FAILED_PRECONDITION naming the path when it cannot be written.
absl::Status WriteFile(const std::string& path, const std::string& bytes);

}  // namespace hybridmap::core

#endif  // HYBRIDMAP_CORE_FILE_IO_H_
