// The tree's one PLY triangle-mesh reader: uploaded models (Admin.UploadModel), the server's
// built-in library, the exporters' model library and the simulator's furniture all read their
// meshes through it. Bytes in, no disk.
#ifndef HYBRIDMAP_CORE_PLY_MESH_H_
#define HYBRIDMAP_CORE_PLY_MESH_H_

#include <cstdint>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "core/hybrid_map.h"

namespace hybridmap::core {

// Triangle mesh from PLY bytes (binary little-endian or ASCII; float or double x y z first in
// `vertex`, other vertex properties skipped; faces `list uchar|ushort|int|uint int|uint`,
// triangles only). At most `max_vertices` / `max_faces`. INVALID_ARGUMENT saying what is wrong
// (header, counts the bytes cannot hold, truncation, index out of range, non-finite vertex),
// RESOURCE_EXHAUSTED over a limit. Nothing is allocated for counts the bytes cannot hold.
absl::StatusOr<TriangleMesh> ParsePlyMesh(absl::string_view bytes, uint32_t max_vertices,
                                          uint32_t max_faces);

}  // namespace hybridmap::core

#endif  // HYBRIDMAP_CORE_PLY_MESH_H_
