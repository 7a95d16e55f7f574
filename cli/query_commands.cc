// `hybridmap tiles|diff|watch|grid|render`: reading a map at a version (docs/query.md).
#include <png.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "cli/cli_common.h"
#include "cli/commands.h"
#include "client/client.h"
#include "core/draco_codec.h"

namespace hybridmap::cli {
namespace {

struct QueryArgs {
  std::string server;
  std::string map_id;
  std::vector<std::string> layers;
  int lod = 0;
  int diff_lod = -1;  // diff: -1 = every LOD
  int64_t version = 0;
  int64_t from_version = 0;
  std::string bbox;
  bool json = false;
  // watch
  bool from_latest = false;
  int64_t count = 0;
  double duration_s = 0.0;
  // grid / render
  double resolution_m = 0.05;
  double min_z = 0.0;
  double max_z = 0.0;
  double max_range_m = 0.0;
  std::string out;
  int max_pixels = 2048;
};

std::string HashHex(uint64_t hash) { return absl::StrFormat("%016x", hash); }

nlohmann::json KeyJson(const core::TileKey& key) {
  return {{"layer", core::LayerName(key.layer)},
          {"lod", key.lod},
          {"ix", key.ix},
          {"iy", key.iy},
          {"iz", key.iz}};
}

std::optional<client::BoundingBox> BoxArg(const QueryArgs& args) {
  if (args.bbox.empty()) return std::nullopt;
  absl::StatusOr<client::BoundingBox> box = ParseBox(args.bbox);
  if (!box.ok()) Fail(box.status(), kExitBadArguments);
  return *box;
}

std::vector<core::Layer> LayersArg(const QueryArgs& args) {
  std::vector<core::Layer> layers;
  for (const std::string& name : args.layers) {
    core::Layer layer;
    if (!core::ParseLayer(name, &layer)) {
      Fail(absl::InvalidArgumentError(absl::StrCat("--layer '", name, "' is not a known layer")),
           kExitBadArguments);
    }
    layers.push_back(layer);
  }
  return layers;
}

void CheckMap(const QueryArgs& args) {
  if (absl::Status s = CheckId("map id", args.map_id, false); !s.ok()) Fail(s, kExitBadArguments);
}

// --- tiles ------------------------------------------------------------------------------------

void Tiles(const QueryArgs& args) {
  CheckMap(args);
  client::Client client(client::CreateChannel(args.server));
  std::vector<core::Layer> layers = LayersArg(args);
  if (layers.empty()) layers = {core::Layer::kPoints};
  client::TileQuery query;
  query.map_id = args.map_id;
  query.bbox = BoxArg(args);
  query.lod = args.lod;
  query.version = args.version;
  // One version for every layer: the first answer fixes it.
  std::vector<client::TileInfo> tiles;
  int64_t version = args.version;
  double edge = 0.0;
  for (const core::Layer layer : layers) {
    query.layer = layer;
    query.version = version;
    absl::StatusOr<client::TileList> list = client.ListTiles(query);
    if (!list.ok()) Fail(list.status(), kExitFailure);
    version = list->version;
    edge = list->tile_edge_m;
    tiles.insert(tiles.end(), list->tiles.begin(), list->tiles.end());
  }
  uint64_t bytes = 0, points = 0;
  for (const client::TileInfo& t : tiles) {
    bytes += t.bytes;
    points += t.point_count;
  }
  if (args.json) {
    nlohmann::json list = nlohmann::json::array();
    for (const client::TileInfo& t : tiles) {
      list.push_back({{"key", KeyJson(t.key)},
                      {"parts", t.parts},
                      {"bytes", t.bytes},
                      {"point_count", t.point_count},
                      {"content_hash", HashHex(t.content_hash)},
                      {"written_in_version", t.written_in_version}});
    }
    std::cout << nlohmann::json{{"map_id", args.map_id},
                                {"version", version},
                                {"tile_edge_m", edge},
                                {"tiles", list}}
                     .dump(2)
              << "\n";
    return;
  }
  std::cout << absl::StrFormat("map %s version %d: %d tiles, %s, %d points (tile edge %g m)\n",
                               args.map_id, version, tiles.size(), FormatBytes(bytes), points,
                               edge);
  if (tiles.empty()) return;
  std::cout << absl::StrFormat("%-28s %5s %10s %9s %-16s %s\n", "TILE", "PARTS", "BYTES", "POINTS",
                               "HASH", "WRITTEN");
  for (const client::TileInfo& t : tiles) {
    std::cout << absl::StrFormat("%-28s %5d %10d %9d %-16s %d\n", t.key.ToString(), t.parts,
                                 t.bytes, t.point_count, HashHex(t.content_hash),
                                 t.written_in_version);
  }
}

// --- diff -------------------------------------------------------------------------------------

void Diff(const QueryArgs& args) {
  CheckMap(args);
  client::Client client(client::CreateChannel(args.server));
  client::DiffQuery query;
  query.map_id = args.map_id;
  query.from_version = args.from_version;
  query.to_version = args.version;
  query.bbox = BoxArg(args);
  query.layers = LayersArg(args);
  if (args.diff_lod >= 0) query.lods = {args.diff_lod};
  absl::StatusOr<client::MapDiff> diff = client.GetDiff(query);
  if (!diff.ok()) Fail(diff.status(), kExitFailure);
  if (args.json) {
    nlohmann::json changes = nlohmann::json::array();
    for (const client::TileChange& c : diff->tiles) {
      changes.push_back({{"kind", client::ChangeKindName(c.kind)},
                         {"key", KeyJson(c.key)},
                         {"from_hash", HashHex(c.from_hash)},
                         {"to_hash", HashHex(c.to_hash)},
                         {"to_bytes", c.to_bytes},
                         {"written_in_version", c.written_in_version}});
    }
    const auto record = [](const client::ObjectRecord& o) {
      const Eigen::Vector3d& p = o.pose.translation;
      return nlohmann::json{{"class", o.class_name},
                            {"model_id", o.model_id},
                            {"position", {p.x(), p.y(), p.z()}},
                            {"score", o.score}};
    };
    nlohmann::json objects = nlohmann::json::array();
    for (const client::ObjectChange& c : diff->objects) {
      nlohmann::json change{{"kind", client::ChangeKindName(c.kind)}, {"object_id", c.object_id}};
      if (c.from.has_value()) change["from"] = record(*c.from);
      if (c.to.has_value()) change["to"] = record(*c.to);
      objects.push_back(std::move(change));
    }
    std::cout << nlohmann::json{{"map_id", diff->map_id},
                                {"from_version", diff->from_version},
                                {"to_version", diff->to_version},
                                {"tiles", changes},
                                {"objects", objects}}
                     .dump(2)
              << "\n";
    return;
  }
  size_t counts[3] = {0, 0, 0};
  for (const client::TileChange& c : diff->tiles) ++counts[static_cast<int>(c.kind)];
  std::cout << absl::StrFormat("map %s %d -> %d: %d added, %d changed, %d removed\n", diff->map_id,
                               diff->from_version, diff->to_version, counts[0], counts[1],
                               counts[2]);
  for (const client::TileChange& c : diff->tiles) {
    std::cout << absl::StrFormat(
        "%-8s %-28s %s\n", client::ChangeKindName(c.kind), c.key.ToString(),
        c.kind == client::ChangeKind::kRemoved
            ? std::string()
            : absl::StrCat(FormatBytes(c.to_bytes), ", written in ", c.written_in_version));
  }
  for (const client::ObjectChange& c : diff->objects) {
    const client::ObjectRecord& o = c.to.has_value() ? *c.to : *c.from;
    const Eigen::Vector3d& p = o.pose.translation;
    std::cout << absl::StrFormat("%-8s object %s (%s, %s) at %.2f, %.2f, %.2f\n",
                                 client::ChangeKindName(c.kind), c.object_id, o.class_name,
                                 o.model_id, p.x(), p.y(), p.z());
  }
}

// --- watch ------------------------------------------------------------------------------------

void Watch(const QueryArgs& args) {
  CheckMap(args);
  client::Client client(client::CreateChannel(args.server));
  client::WatchQuery query;
  query.map_id = args.map_id;
  query.bbox = BoxArg(args);
  query.layers = LayersArg(args);
  query.from_version = args.version;
  query.start_at_latest = args.from_latest;
  query.duration = std::chrono::milliseconds(static_cast<int64_t>(args.duration_s * 1000.0));
  int64_t seen = 0;
  const absl::Status status = client.WatchMap(query, [&](const client::MapEvent& e) {
    if (args.json) {
      nlohmann::json keys = nlohmann::json::array();
      for (const core::TileKey& key : e.changed) keys.push_back(KeyJson(key));
      std::cout << nlohmann::json{{"map_id", e.map_id},
                                  {"version", e.version},
                                  {"cause", e.cause},
                                  {"created_ns", e.created_ns},
                                  {"changed", keys}}
                       .dump()
                << std::endl;
    } else {
      std::cout << absl::StrFormat("version %d  %s  %s  %d tiles changed\n", e.version,
                                   FormatTimeNs(e.created_ns), e.cause, e.changed.size())
                << std::flush;
    }
    return args.count <= 0 || ++seen < args.count;
  });
  if (!status.ok()) Fail(status, kExitFailure);
}

// --- grid -------------------------------------------------------------------------------------

// ROS map_server conventions (map_saver): occupied 0, free 254, unknown 205; row 0 at the top.
absl::Status WritePgmYaml(const client::OccupancyGrid& grid, const std::string& base) {
  const std::string pgm = base + ".pgm";
  std::ofstream out(pgm, std::ios::binary | std::ios::trunc);
  out << "P5\n# hybridmap " << grid.map_id << " version " << grid.version << "\n"
      << grid.width << " " << grid.height << "\n255\n";
  std::vector<unsigned char> row(grid.width);
  for (int64_t y = static_cast<int64_t>(grid.height) - 1; y >= 0; --y) {
    for (uint32_t x = 0; x < grid.width; ++x) {
      const int8_t cell = grid.cells[static_cast<size_t>(y) * grid.width + x];
      row[x] = cell == 100 ? 0 : cell == 0 ? 254 : 205;
    }
    out.write(reinterpret_cast<const char*>(row.data()), static_cast<std::streamsize>(row.size()));
  }
  if (!out.good()) return absl::UnavailableError(absl::StrCat("cannot write ", pgm));
  YAML::Emitter yaml;
  yaml << YAML::BeginMap;
  yaml << YAML::Key << "image" << YAML::Value << std::filesystem::path(pgm).filename().string();
  yaml << YAML::Key << "mode" << YAML::Value << "trinary";
  yaml << YAML::Key << "resolution" << YAML::Value << grid.resolution_m;
  yaml << YAML::Key << "origin" << YAML::Value << YAML::Flow << YAML::BeginSeq << grid.origin.x()
       << grid.origin.y() << 0.0 << YAML::EndSeq;
  yaml << YAML::Key << "negate" << YAML::Value << 0;
  yaml << YAML::Key << "occupied_thresh" << YAML::Value << 0.65;
  yaml << YAML::Key << "free_thresh" << YAML::Value << 0.25;
  yaml << YAML::EndMap;
  std::ofstream y(base + ".yaml", std::ios::trunc);
  y << yaml.c_str() << "\n";
  if (!y.good()) return absl::UnavailableError(absl::StrCat("cannot write ", base, ".yaml"));
  return absl::OkStatus();
}

void Grid(const QueryArgs& args) {
  CheckMap(args);
  std::optional<client::BoundingBox> box = BoxArg(args);
  client::Client client(client::CreateChannel(args.server));
  if (!box.has_value()) {
    absl::StatusOr<client::MapInfo> info = client.GetMapInfo(args.map_id);
    if (!info.ok()) Fail(info.status(), kExitFailure);
    if ((info->bounds_min.array() > info->bounds_max.array()).any()) {
      Fail(absl::NotFoundError(absl::StrCat("map ", args.map_id, " has no points; give --bbox")),
           kExitFailure);
    }
    box = client::BoundingBox{info->bounds_min, info->bounds_max};
  }
  client::GridQuery query;
  query.map_id = args.map_id;
  query.bbox = *box;
  query.resolution_m = args.resolution_m;
  query.min_z = args.min_z;
  query.max_z = args.max_z;
  query.max_range_m = args.max_range_m;
  query.version = args.version;
  absl::StatusOr<client::OccupancyGrid> grid = client.GetOccupancyGrid(query);
  if (!grid.ok()) Fail(grid.status(), kExitFailure);
  std::string base = args.out;
  for (const char* ext : {".pgm", ".yaml"}) {
    if (base.size() > 5 && base.substr(base.size() - std::string(ext).size()) == ext) {
      base.resize(base.size() - std::string(ext).size());
    }
  }
  if (absl::Status s = WritePgmYaml(*grid, base); !s.ok()) Fail(s, kExitFailure);
  if (args.json) {
    std::cout << nlohmann::json{{"map_id", grid->map_id},
                                {"version", grid->version},
                                {"width", grid->width},
                                {"height", grid->height},
                                {"resolution_m", grid->resolution_m},
                                {"origin", {grid->origin.x(), grid->origin.y()}},
                                {"occupied", grid->occupied},
                                {"free", grid->free},
                                {"poses", grid->poses},
                                {"lod", grid->lod},
                                {"pgm", base + ".pgm"},
                                {"yaml", base + ".yaml"}}
                     .dump(2)
              << "\n";
    return;
  }
  std::cout << absl::StrFormat(
      "grid of map %s at version %d: %d x %d cells of %g m, %d occupied, %d free, %d unknown "
      "(rays from %d poses, lod %d) -> %s.pgm, %s.yaml\n",
      grid->map_id, grid->version, grid->width, grid->height, grid->resolution_m, grid->occupied,
      grid->free, grid->cells.size() - grid->occupied - grid->free, grid->poses, grid->lod, base,
      base);
}

// --- render -----------------------------------------------------------------------------------

// Colour of each layer, RGB.
constexpr std::array<std::array<uint8_t, 3>, core::kLayerCount> kLayerColours = {{
    {{150, 150, 150}},  // points: grey (shaded by height)
    {{40, 90, 220}},    // structure: blue
    {{220, 40, 40}},    // objects: red
    {{40, 170, 60}},    // meshes: green
    {{240, 150, 20}},   // clusters: orange
}};

absl::Status WritePng(const std::string& path, uint32_t width, uint32_t height,
                      const std::vector<uint8_t>& rgb) {
  std::unique_ptr<FILE, int (*)(FILE*)> file(std::fopen(path.c_str(), "wb"), &std::fclose);
  if (!file) return absl::UnavailableError(absl::StrCat("cannot open ", path));
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png != nullptr ? png_create_info_struct(png) : nullptr;
  if (png == nullptr || info == nullptr) {
    png_destroy_write_struct(&png, &info);
    return absl::InternalError("libpng could not start");
  }
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    return absl::UnavailableError(absl::StrCat("libpng failed writing ", path));
  }
  png_init_io(png, file.get());
  png_set_IHDR(png, info, width, height, 8, PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
               PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_write_info(png, info);
  for (uint32_t y = 0; y < height; ++y) {
    png_write_row(png, const_cast<png_bytep>(&rgb[static_cast<size_t>(y) * width * 3]));
  }
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return absl::OkStatus();
}

// Grey of a point of the points layer, by its height in the box: the lowest kLowestGrey, the
// highest kLowestGrey - kGreySpan (darker is higher).
constexpr int kLowestGrey = 200;
constexpr int kGreySpan = 170;
// A box of no height shades every point as the lowest: its height is taken as at least this.
constexpr double kMinShadeExtentM = 1e-6;

// The top view being painted: one pixel per pixel_m square of the box, row 0 at max y, white.
struct Canvas {
  client::BoundingBox box;
  Eigen::Vector3d extent;
  double pixel_m = 0.0;
  uint32_t width = 0, height = 0;
  std::vector<uint8_t> rgb;
  std::vector<float> top;  // per pixel, the height of the last point drawn (-inf: none)
};

// The canvas over `box`: pixels of --resolution, coarser when --max-pixels needs it.
Canvas CanvasOver(const client::BoundingBox& box, const QueryArgs& args) {
  Canvas c;
  c.box = box;
  c.extent = box.max - box.min;
  double pixel = args.resolution_m;
  pixel = std::max(pixel, std::max(c.extent.x(), c.extent.y()) / args.max_pixels);
  c.pixel_m = pixel;
  c.width = static_cast<uint32_t>(std::max(1.0, std::ceil(c.extent.x() / pixel)));
  c.height = static_cast<uint32_t>(std::max(1.0, std::ceil(c.extent.y() / pixel)));
  c.rgb.assign(static_cast<size_t>(c.width) * c.height * 3, 255);
  c.top.assign(static_cast<size_t>(c.width) * c.height, -INFINITY);
  return c;
}

// Paints the points of `cloud` inside the box in the colour of layer `l` (points: grey by height,
// the highest one of a pixel wins; other layers over them). Returns the points painted.
size_t Paint(const core::PointCloud& cloud, int l, Canvas* canvas) {
  const client::BoundingBox& box = canvas->box;
  const double pixel = canvas->pixel_m;
  const uint32_t width = canvas->width, height = canvas->height;
  size_t drawn = 0;
  for (const Eigen::Vector3f& p : cloud.points) {
    const double fx = (p.x() - box.min.x()) / pixel;
    const double fy = (box.max.y() - p.y()) / pixel;  // row 0 at the top (max y)
    if (fx < 0 || fy < 0 || fx >= width || fy >= height || p.z() < box.min.z() ||
        p.z() > box.max.z()) {
      continue;
    }
    const size_t i = static_cast<size_t>(fy) * width + static_cast<size_t>(fx);
    if (l == 0 && p.z() < canvas->top[i]) continue;  // points: the highest one wins
    canvas->top[i] = p.z();
    std::array<uint8_t, 3> c = kLayerColours[static_cast<size_t>(l)];
    if (l == 0) {
      const double shade = std::clamp(
          (p.z() - box.min.z()) / std::max(canvas->extent.z(), kMinShadeExtentM), 0.0, 1.0);
      const auto g = static_cast<uint8_t>(kLowestGrey - kGreySpan * shade);
      c = {g, g, g};
    }
    std::copy(c.begin(), c.end(), canvas->rgb.begin() + static_cast<std::ptrdiff_t>(i * 3));
    ++drawn;
  }
  return drawn;
}

// --bbox, else the map's bounds; ends the command when the map is empty.
client::BoundingBox RenderBox(const QueryArgs& args, const client::MapInfo& info) {
  std::optional<client::BoundingBox> box = BoxArg(args);
  if (box.has_value()) return *box;
  if ((info.bounds_min.array() > info.bounds_max.array()).any()) {
    Fail(absl::NotFoundError(absl::StrCat("map ", args.map_id, " is empty; nothing to render")),
         kExitFailure);
  }
  return client::BoundingBox{info.bounds_min, info.bounds_max};
}

void PrintRendered(const QueryArgs& args, const Canvas& canvas, int64_t version, size_t drawn,
                   size_t skipped_tiles) {
  if (args.json) {
    std::cout << nlohmann::json{{"map_id", args.map_id},          {"version", version},
                                {"width", canvas.width},          {"height", canvas.height},
                                {"pixel_m", canvas.pixel_m},      {"points_drawn", drawn},
                                {"skipped_parts", skipped_tiles}, {"png", args.out}}
                     .dump(2)
              << "\n";
    return;
  }
  std::cout << absl::StrFormat(
      "rendered map %s at version %d: %d x %d px of %g m, %d points -> %s\n", args.map_id, version,
      canvas.width, canvas.height, canvas.pixel_m, drawn, args.out);
}

void Render(const QueryArgs& args) {
  CheckMap(args);
  client::Client client(client::CreateChannel(args.server));
  absl::StatusOr<client::MapInfo> info = client.GetMapInfo(args.map_id);
  if (!info.ok()) Fail(info.status(), kExitFailure);
  Canvas canvas = CanvasOver(RenderBox(args, *info), args);

  client::TileQuery query;
  query.map_id = args.map_id;
  query.bbox = canvas.box;
  query.lod = args.lod;
  query.version = args.version;
  int64_t version = args.version;
  size_t drawn = 0, skipped_tiles = 0;
  core::DracoDecodeLimits limits;
  // Points first, other layers painted over them.
  for (int l = 0; l < core::kLayerCount; ++l) {
    query.layer = static_cast<core::Layer>(l);
    query.version = version;
    absl::StatusOr<client::TileList> list = client.ListTiles(query);
    if (!list.ok()) Fail(list.status(), kExitFailure);
    version = list->version;
    for (const client::TileInfo& t : list->tiles) {
      absl::StatusOr<client::Tile> tile = client.GetTile(args.map_id, t.key, version);
      if (!tile.ok()) Fail(tile.status(), kExitFailure);
      for (const client::TilePartData& part : tile->parts) {
        absl::StatusOr<core::PointCloud> cloud = core::DecodeDraco(part.data, limits);
        if (!cloud.ok()) {
          ++skipped_tiles;  // not a point cloud (structured records of a later layer)
          continue;
        }
        drawn += Paint(*cloud, l, &canvas);
      }
    }
  }
  if (absl::Status s = WritePng(args.out, canvas.width, canvas.height, canvas.rgb); !s.ok()) {
    Fail(s, kExitFailure);
  }
  PrintRendered(args, canvas, version, drawn, skipped_tiles);
}

void AddCommon(CLI::App* command, QueryArgs* args, bool with_version = true) {
  AddServerOption(*command, &args->server);
  command->add_option("map", args->map_id, "map id")->required();
  if (with_version) {
    command->add_option("--version", args->version, "map version (0: latest)")
        ->check(CLI::NonNegativeNumber)
        ->capture_default_str();
  }
  command->add_option("--bbox", args->bbox, "minx,miny,minz,maxx,maxy,maxz in metres");
  command->add_flag("--json", args->json, "print JSON");
}

}  // namespace

void AddQueryCommands(CLI::App& app) {
  auto args = std::make_shared<QueryArgs>();

  CLI::App* tiles = app.add_subcommand("tiles", "list the tiles of a map at one version");
  AddCommon(tiles, args.get());
  tiles->add_option("--layer", args->layers, "layer (repeat for several; default points)");
  tiles->add_option("--lod", args->lod, "level of detail 0..3")
      ->check(CLI::Range(0, core::kLodCount - 1))
      ->capture_default_str();
  tiles->callback([args] { Tiles(*args); });

  CLI::App* diff = app.add_subcommand("diff", "tiles added, changed, removed between versions");
  AddCommon(diff, args.get());
  diff->add_option("--from", args->from_version, "from this version (0: the empty map)")
      ->check(CLI::NonNegativeNumber);
  diff->add_option("--layer", args->layers, "layer (repeat; default every layer)");
  diff->add_option("--lod", args->diff_lod, "only this LOD (-1: every LOD)")
      ->check(CLI::Range(-1, core::kLodCount - 1));
  diff->callback([args] { Diff(*args); });

  CLI::App* watch = app.add_subcommand(
      "watch", "print one line per committed version touching the region, as they come");
  AddCommon(watch, args.get());
  watch->get_option("--version")->description("events for versions after this one");
  watch->add_flag("--latest", args->from_latest, "only versions committed from now on");
  watch->add_option("--layer", args->layers, "layer (repeat; default every layer)");
  watch->add_option("--count", args->count, "stop after this many events (0: never)");
  watch->add_option("--duration", args->duration_s, "stop after this many seconds (0: never)");
  watch->callback([args] { Watch(*args); });

  CLI::App* grid = app.add_subcommand(
      "grid", "2D occupancy grid of the points layer as ROS map_server PGM + YAML");
  AddCommon(grid, args.get());
  grid->add_option("--resolution", args->resolution_m, "cell edge, metres")->capture_default_str();
  grid->add_option("--min-z", args->min_z, "obstacle band bottom, metres");
  grid->add_option("--max-z", args->max_z, "obstacle band top, metres (both 0: every z)");
  grid->add_option("--max-range", args->max_range_m, "ray length for free space (0: 10 m)");
  grid->add_option("--out", args->out, "output base name: writes BASE.pgm and BASE.yaml")
      ->required();
  grid->callback([args] { Grid(*args); });

  CLI::App* render = app.add_subcommand(
      "render", "top-down PNG of the map, coloured by layer (points shaded by height)");
  AddCommon(render, args.get());
  render->add_option("--pixel", args->resolution_m, "pixel edge, metres")->capture_default_str();
  render->add_option("--max-pixels", args->max_pixels, "longest side at most, pixels")
      ->check(CLI::Range(16, 16384))
      ->capture_default_str();
  render->add_option("--lod", args->lod, "level of detail 0..3")
      ->check(CLI::Range(0, core::kLodCount - 1));
  render->add_option("--out", args->out, "output PNG")->required();
  render->callback([args] { Render(*args); });
}

}  // namespace hybridmap::cli
