// The replica's directory: one file per tile part and manifest.txt (client/region_replica.h).
//
// manifest.txt, one record per line, space-separated:
//   hybridmap-replica 1
//   map <map_id>
//   lod <lod>
//   layers <layer> ...
//   bbox none | bbox <minx> <miny> <minz> <maxx> <maxy> <maxz>
//   version <version>
//   tiles <count>
//   tile <layer> <lod> <ix> <iy> <iz> <content hash, 16 hex digits> <written_in_version> <parts>
//   part <codec> <codec_version> <point_count>         (one line per part, after its tile)
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <system_error>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "client/region_replica.h"
#include "core/content_hash.h"
#include "core/file_io.h"

namespace hybridmap::client {
namespace {

namespace fs = std::filesystem;

constexpr char kManifestMagic[] = "hybridmap-replica";

// "points_0_3_-1_0."
std::string TilePrefix(const core::TileKey& key) {
  return absl::StrCat(core::LayerName(key.layer), "_", key.lod, "_", key.ix, "_", key.iy, "_",
                      key.iz, ".");
}

// A replica file that cannot be written is the client's own failure: INTERNAL, naming it.
absl::Status WriteReplicaFile(const fs::path& path, const std::string& bytes) {
  absl::Status s = core::WriteFile(path.string(), bytes);
  if (!s.ok()) return absl::InternalError(absl::StrCat("replica: ", s.message()));
  return s;
}

// Removes the part files of `key` from part `first` on (up to the first index without a file).
void RemoveTileFiles(const fs::path& dir, const core::TileKey& key, size_t first) {
  std::error_code ec;
  for (size_t i = first;; ++i) {
    const bool draco = fs::remove(dir / ReplicaPartFileName(key, i, core::kDracoCodecName), ec);
    const bool other = fs::remove(dir / ReplicaPartFileName(key, i, ""), ec);
    if (!draco && !other) return;
  }
}

std::string ManifestText(const ReplicaManifest& m) {
  std::ostringstream out;
  out << kManifestMagic << " " << m.format << "\nmap " << m.map_id << "\nlod " << m.lod
      << "\nlayers";
  for (const core::Layer layer : m.layers) out << " " << core::LayerName(layer);
  out << "\nbbox";
  if (!m.bbox.has_value()) out << " none";
  if (m.bbox.has_value()) {
    for (const Eigen::Vector3d* v : {&m.bbox->min, &m.bbox->max}) {
      for (int i = 0; i < 3; ++i) out << absl::StrFormat(" %.17g", (*v)[i]);
    }
  }
  out << "\nversion " << m.version << "\ntiles " << m.tiles.size() << "\n";
  for (const ReplicaTile& t : m.tiles) {
    out << absl::StrFormat("tile %s %d %d %d %d %016x %d %d\n", core::LayerName(t.key.layer),
                           t.key.lod, t.key.ix, t.key.iy, t.key.iz, t.content_hash,
                           t.written_in_version, t.parts.size());
    for (const TilePartData& p : t.parts) {
      out << "part " << p.codec << " " << p.codec_version << " " << p.point_count << "\n";
    }
  }
  return out.str();
}

// Reads "<word> <rest>" and checks the word.
bool Expect(std::istringstream& in, const char* word) {
  std::string got;
  return static_cast<bool>(in >> got) && got == word;
}

bool ParseLayerWords(std::istringstream& line, std::vector<core::Layer>* layers) {
  std::string name;
  while (line >> name) {
    core::Layer layer;
    if (!core::ParseLayer(name, &layer)) return false;
    layers->push_back(layer);
  }
  return !layers->empty();
}

bool ParseBoxLine(std::istringstream& line, std::optional<BoundingBox>* bbox) {
  std::string first;
  if (!(line >> first)) return false;
  if (first == "none") return true;
  BoundingBox box;
  std::istringstream rest(first);
  if (!(rest >> box.min[0]) || !(line >> box.min[1] >> box.min[2])) return false;
  if (!(line >> box.max[0] >> box.max[1] >> box.max[2])) return false;
  *bbox = box;
  return true;
}

// The header lines up to and including `tiles <count>`.
bool ParseHeader(std::istream& in, ReplicaManifest* m, size_t* tiles) {
  std::string text;
  const auto next = [&](const char* word, std::istringstream* line) {
    if (!std::getline(in, text)) return false;
    *line = std::istringstream(text);
    return Expect(*line, word);
  };
  std::istringstream line;
  if (!next(kManifestMagic, &line) || !(line >> m->format) || m->format != kReplicaManifestFormat)
    return false;
  if (!next("map", &line) || !(line >> m->map_id)) return false;
  if (!next("lod", &line) || !(line >> m->lod)) return false;
  if (!next("layers", &line) || !ParseLayerWords(line, &m->layers)) return false;
  if (!next("bbox", &line) || !ParseBoxLine(line, &m->bbox)) return false;
  if (!next("version", &line) || !(line >> m->version)) return false;
  return next("tiles", &line) && static_cast<bool>(line >> *tiles);
}

bool ParseTile(std::istream& in, ReplicaTile* tile) {
  std::string text, layer_name, hash_hex;
  if (!std::getline(in, text)) return false;
  std::istringstream line(text);
  size_t parts = 0;
  if (!Expect(line, "tile") ||
      !(line >> layer_name >> tile->key.lod >> tile->key.ix >> tile->key.iy >> tile->key.iz >>
        hash_hex >> tile->written_in_version >> parts) ||
      !core::ParseLayer(layer_name, &tile->key.layer)) {
    return false;
  }
  tile->content_hash = std::stoull(hash_hex, nullptr, 16);
  for (size_t i = 0; i < parts; ++i) {
    if (!std::getline(in, text)) return false;
    std::istringstream part_line(text);
    TilePartData part;
    if (!Expect(part_line, "part") ||
        !(part_line >> part.codec >> part.codec_version >> part.point_count)) {
      return false;
    }
    tile->parts.push_back(std::move(part));
  }
  return true;
}

}  // namespace

std::string ReplicaPartFileName(const core::TileKey& key, size_t part, const std::string& codec) {
  return absl::StrCat(TilePrefix(key), part, codec == core::kDracoCodecName ? ".drc" : ".bin");
}

absl::StatusOr<ReplicaManifest> ReadReplicaManifest(const std::string& directory) {
  const fs::path path = fs::path(directory) / kReplicaManifestName;
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat("no replica manifest ", path.string()));
  ReplicaManifest manifest;
  size_t count = 0;
  bool ok = false;
  try {
    ok = ParseHeader(in, &manifest, &count);
    for (size_t i = 0; ok && i < count; ++i) {
      ReplicaTile tile;
      ok = ParseTile(in, &tile);
      manifest.tiles.push_back(std::move(tile));
    }
  } catch (const std::exception&) {  // std::stoull of a bad hash
    ok = false;
  }
  if (!ok) {
    return absl::DataLossError(absl::StrCat(path.string(), " is not a replica manifest of format ",
                                            kReplicaManifestFormat,
                                            " (remove the directory to start afresh)"));
  }
  return manifest;
}

ReplicaTiles LoadReplicaTiles(const std::string& directory, const ReplicaManifest& manifest) {
  ReplicaTiles tiles;
  for (const ReplicaTile& entry : manifest.tiles) {
    auto tile = std::make_shared<ReplicaTile>(entry);
    uint64_t hash = core::kFnv1a64Offset;
    bool intact = true;
    for (size_t i = 0; intact && i < tile->parts.size(); ++i) {
      TilePartData& part = tile->parts[i];
      absl::StatusOr<std::string> data = core::ReadFile(
          (fs::path(directory) / ReplicaPartFileName(tile->key, i, part.codec)).string());
      intact = data.ok();
      if (intact) part.data = std::move(*data);
      hash = core::Fnv1a64(part.data, hash);
    }
    if (intact && hash == tile->content_hash) tiles[tile->key] = std::move(tile);
  }
  return tiles;
}

absl::Status WriteReplica(const std::string& directory, const ReplicaManifest& manifest,
                          const std::vector<const ReplicaTile*>& written,
                          const std::vector<core::TileKey>& removed) {
  const fs::path dir(directory);
  for (const ReplicaTile* tile : written) {
    for (size_t i = 0; i < tile->parts.size(); ++i) {
      const TilePartData& part = tile->parts[i];
      absl::Status s =
          WriteReplicaFile(dir / ReplicaPartFileName(tile->key, i, part.codec), part.data);
      if (!s.ok()) return s;
    }
    RemoveTileFiles(dir, tile->key, tile->parts.size());  // a changed tile may have fewer parts
  }
  const fs::path temporary = dir / absl::StrCat(kReplicaManifestName, ".tmp");
  if (absl::Status s = WriteReplicaFile(temporary, ManifestText(manifest)); !s.ok()) return s;
  std::error_code ec;
  fs::rename(temporary, dir / kReplicaManifestName, ec);
  if (ec) {
    return absl::InternalError(absl::StrCat(
        "replica: cannot replace ", (dir / kReplicaManifestName).string(), ": ", ec.message()));
  }
  for (const core::TileKey& key : removed) RemoveTileFiles(dir, key, 0);
  return absl::OkStatus();
}

}  // namespace hybridmap::client
