#include "service/query_args.h"

#include <cmath>
#include <limits>
#include <set>

#include "absl/strings/str_cat.h"
#include "proto/wire.h"

namespace hybridmap::service {

std::vector<core::Layer> AllLayers() {
  std::vector<core::Layer> layers;
  for (int i = 0; i < core::kLayerCount; ++i) layers.push_back(static_cast<core::Layer>(i));
  return layers;
}

absl::StatusOr<core::Layer> ParseLayerArg(const std::string& name, absl::string_view field) {
  core::Layer layer = core::Layer::kPoints;
  if (!core::ParseLayer(name.empty() ? std::string(kDefaultLayer) : name, &layer)) {
    std::string known;
    for (const core::Layer l : AllLayers()) {
      absl::StrAppend(&known, known.empty() ? "" : ", ", core::LayerName(l));
    }
    return absl::InvalidArgumentError(
        absl::StrCat(field, " \"", name, "\" is not a known layer (", known, ")"));
  }
  return layer;
}

absl::StatusOr<std::vector<core::Layer>> ParseLayersArg(
    const google::protobuf::RepeatedPtrField<std::string>& names, absl::string_view field,
    const std::vector<core::Layer>& if_empty) {
  if (names.empty()) return if_empty;
  std::vector<core::Layer> layers;
  std::set<core::Layer> seen;
  for (int i = 0; i < names.size(); ++i) {
    if (names[i].empty()) {
      return absl::InvalidArgumentError(absl::StrCat(field, "[", i, "] is empty"));
    }
    absl::StatusOr<core::Layer> layer = ParseLayerArg(names[i], absl::StrCat(field, "[", i, "]"));
    if (!layer.ok()) return layer.status();
    if (!seen.insert(*layer).second) {
      return absl::InvalidArgumentError(
          absl::StrCat(field, "[", i, "] \"", names[i], "\" is given twice"));
    }
    layers.push_back(*layer);
  }
  return layers;
}

absl::Status CheckLod(uint32_t lod, absl::string_view field) {
  if (lod >= static_cast<uint32_t>(core::kLodCount)) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " ", lod, " is out of range 0..", core::kLodCount - 1));
  }
  return absl::OkStatus();
}

absl::Status CheckVersionArg(int64_t version, absl::string_view field) {
  if (version < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " ", version, " is negative (0 asks for the latest version)"));
  }
  return absl::OkStatus();
}

absl::Status CheckBox(const v1::BoundingBox& box) {
  if (!box.has_min() || !box.has_max()) {
    return absl::InvalidArgumentError(
        absl::StrCat("bbox.", box.has_min() ? "max" : "min", " is missing"));
  }
  const double min[3] = {box.min().x(), box.min().y(), box.min().z()};
  const double max[3] = {box.max().x(), box.max().y(), box.max().z()};
  constexpr const char* kAxes[3] = {"x", "y", "z"};
  for (int a = 0; a < 3; ++a) {
    if (!std::isfinite(min[a]) || !std::isfinite(max[a])) {
      return absl::InvalidArgumentError(absl::StrCat(
          "bbox.", std::isfinite(min[a]) ? "max." : "min.", kAxes[a], " is not finite"));
    }
    if (min[a] > max[a]) {
      return absl::InvalidArgumentError(absl::StrCat("bbox is inverted: min.", kAxes[a], " ",
                                                     min[a], " > max.", kAxes[a], " ", max[a]));
    }
  }
  return absl::OkStatus();
}

namespace {

// floor(v / edge) clamped to int32 (a box reaching beyond the index range covers its ends).
int32_t TileIndex(double v, double edge) {
  const double index = std::floor(v / edge);
  if (index <= static_cast<double>(std::numeric_limits<int32_t>::min())) {
    return std::numeric_limits<int32_t>::min();
  }
  if (index >= static_cast<double>(std::numeric_limits<int32_t>::max())) {
    return std::numeric_limits<int32_t>::max();
  }
  return static_cast<int32_t>(index);
}

}  // namespace

storage::TileBox ToTileBox(const v1::BoundingBox& box, double tile_edge_m) {
  storage::TileBox tiles;
  tiles.min_ix = TileIndex(box.min().x(), tile_edge_m);
  tiles.min_iy = TileIndex(box.min().y(), tile_edge_m);
  tiles.min_iz = TileIndex(box.min().z(), tile_edge_m);
  tiles.max_ix = TileIndex(box.max().x(), tile_edge_m);
  tiles.max_iy = TileIndex(box.max().y(), tile_edge_m);
  tiles.max_iz = TileIndex(box.max().z(), tile_edge_m);
  return tiles;
}

bool InTileBox(const core::TileKey& key, const storage::TileBox& box) {
  return key.ix >= box.min_ix && key.ix <= box.max_ix && key.iy >= box.min_iy &&
         key.iy <= box.max_iy && key.iz >= box.min_iz && key.iz <= box.max_iz;
}

absl::StatusOr<core::Version> ResolveVersion(int64_t requested, const storage::VersionRange& range,
                                             const std::string& map, absl::string_view field) {
  if (requested == 0) return range.latest;
  if (requested > range.latest) {
    return absl::OutOfRangeError(absl::StrCat(field, " ", requested,
                                              " was never committed: the latest version of map \"",
                                              map, "\" is ", range.latest));
  }
  if (requested < range.oldest) {
    return absl::OutOfRangeError(absl::StrCat(
        field, " ", requested, " of map \"", map,
        "\" was folded by history compaction; the oldest readable version is ", range.oldest));
  }
  return requested;
}

absl::StatusOr<core::TileKey> TileKeyArg(const v1::TileKey& proto, absl::string_view field) {
  if (!proto.layer().empty()) return wire::FromProto(proto, field);
  v1::TileKey with_layer = proto;
  with_layer.set_layer(kDefaultLayer);
  return wire::FromProto(with_layer, field);
}

}  // namespace hybridmap::service
