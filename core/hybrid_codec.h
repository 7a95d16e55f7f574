// Tile payloads of the hybrid layers `structure`, `objects`, `meshes` and `clusters`
// (format: docs/hybrid_map_format.md).
//
// A payload is one tile part: a small versioned binary container (magic "HMHL", format version,
// layer, record count, body length) holding records of one layer. Records are exact (ids, kinds,
// plane coefficients, outlines, object poses as float64) except point sets and meshes, which are
// Draco-compressed (quantisation bound: DracoQuantizationBound over the record's extent).
//
// Tiling: a plane is cut into one fragment per tile its inliers fall into (every fragment carries
// the full record: coefficients, outline); decoding merges fragments by plane id. An object goes
// to the tile of its position, a mesh and a cluster to the tile of their centroid. All hybrid
// tiles are LOD 0.
//
// Thread safety: every function is reentrant. Nothing aborts on bad data: a malformed, truncated
// or oversized payload is INVALID_ARGUMENT / RESOURCE_EXHAUSTED with a message saying where.
#ifndef HYBRIDMAP_CORE_HYBRID_CODEC_H_
#define HYBRIDMAP_CORE_HYBRID_CODEC_H_

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "core/hybrid_map.h"
#include "core/tile_key.h"

namespace hybridmap::core {

// Stored as TilePart::codec / codec_version beside every hybrid-layer payload.
inline constexpr char kHybridCodecName[] = "hybridmap-layer";
inline constexpr uint8_t kHybridFormatVersion = 1;
inline constexpr char kHybridCodecVersion[] = "1";
inline constexpr char kHybridMagic[] = "HMHL";  // 4 bytes, no terminator stored
inline constexpr size_t kHybridHeaderBytes = 16;

struct HybridEncodeOptions {
  double tile_edge_m = 8.0;  // the map's tile edge (> 0)
  // A tile's records are packed into parts of about this size (a single larger record gets a
  // part of its own).
  size_t target_part_bytes = 256 * 1024;
  int point_quantization_bits = 14;  // inliers and clusters, over each record's extent
  int mesh_quantization_bits = 14;   // mesh vertices, over each mesh's extent
  int compression_level = 7;         // Draco 0..10
};

// Hard limits checked before anything large is allocated.
struct HybridDecodeLimits {
  size_t max_payload_bytes = size_t{8} << 20;
  uint32_t max_records = 100'000;
  uint32_t max_points_per_record = 5'000'000;  // inliers, cluster points, mesh vertices/faces
  uint32_t max_outline_points = 100'000;
  uint32_t max_string_bytes = 1024;
};

struct HybridTilePart {
  std::string payload;
  // Points + mesh vertices in the part as a decoder gets them back (TilePart::point_count): for a
  // mesh Draco's count (duplicates merged, unused vertices dropped, non-manifold ones split).
  uint32_t point_count = 0;
};

struct HybridTile {
  TileKey key;  // layer kStructure..kClusters, lod 0
  std::vector<HybridTilePart> parts;
};

// The tiles of every non-empty hybrid layer of `map`, sorted by key. INVALID_ARGUMENT for
// non-finite coordinates or poses, a mesh index out of range, strings over the limit, a
// duplicated plane/mesh/cluster/object id, or options out of range.
absl::StatusOr<std::vector<HybridTile>> EncodeHybridTiles(const HybridMap& map,
                                                          const HybridEncodeOptions& options);

// Encodes records of one layer as a single payload (no tiling; the building block of
// EncodeHybridTiles, also used to ship a region's objects in one blob).
absl::StatusOr<std::string> EncodeStructurePayload(const std::vector<StructurePlane>& planes,
                                                   const HybridEncodeOptions& options);
absl::StatusOr<std::string> EncodeObjectsPayload(const std::vector<ObjectInstance>& objects);
absl::StatusOr<std::string> EncodeMeshesPayload(const std::vector<TriangleMesh>& meshes,
                                                const HybridEncodeOptions& options);
absl::StatusOr<std::string> EncodeClustersPayload(const std::vector<Cluster>& clusters,
                                                  const HybridEncodeOptions& options);

// The layer a payload holds (checks the header only).
absl::StatusOr<Layer> InspectHybridPayload(absl::string_view payload,
                                           const HybridDecodeLimits& limits);

// Decodes one payload and adds its records to `map`. Plane fragments with an id already in
// `map` are merged (inliers appended; coefficients and outline must agree, else INVALID_ARGUMENT);
// objects, meshes and clusters with an id already present are INVALID_ARGUMENT. On error `map`
// is unchanged.
absl::Status DecodeHybridPayload(absl::string_view payload, const HybridDecodeLimits& limits,
                                 HybridMap* map);

}  // namespace hybridmap::core

#endif  // HYBRIDMAP_CORE_HYBRID_CODEC_H_
