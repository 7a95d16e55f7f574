// `hybridmap render`: a top-down PNG of a map that explains itself. Each layer in its own colours
// (floor and walls of the structure by kind, ceilings as outlines, meshes, objects as labelled
// footprints, the remaining points by their height above the floor), a legend and a scale bar.
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "cli/cli_common.h"
#include "cli/commands.h"
#include "cli/hybrid_commands.h"
#include "cli/raster.h"
#include "client/client.h"
#include "core/draco_codec.h"

namespace hybridmap::cli {
namespace {

struct RenderArgs {
  std::string server;
  std::string map_id;
  int64_t version = 0;
  std::string bbox;
  std::vector<std::string> layers;  // empty: points, structure, objects, meshes
  double pixel_m = 0.05;
  int max_pixels = 2048;
  int lod = 0;
  std::string out;
  bool json = false;
};

constexpr Rgb kWhite = {255, 255, 255};
constexpr Rgb kInk = {30, 30, 30};
constexpr Rgb kFloor = {236, 228, 208};
constexpr Rgb kWall = {35, 60, 150};
constexpr Rgb kCeiling = {120, 170, 230};
constexpr Rgb kMesh = {60, 160, 80};
constexpr Rgb kObject = {215, 40, 40};
// Points are coloured by height above the floor on this ramp (blue low .. red high), 0..kRampTopM.
constexpr double kRampTopM = 2.0;
constexpr std::array<Rgb, 5> kRamp = {
    {{{40, 80, 200}}, {{40, 170, 200}}, {{90, 190, 90}}, {{235, 190, 40}}, {{200, 60, 40}}}};
// Points within this of the floor or a ceiling are the structure's, not "remaining" points.
constexpr double kStructureBandM = 0.06;
constexpr int kLegendPadding = 8;

Rgb RampColour(double height_m) {
  const double t = std::clamp(height_m / kRampTopM, 0.0, 1.0) * (kRamp.size() - 1);
  const size_t i = std::min(static_cast<size_t>(t), kRamp.size() - 2);
  const double f = t - static_cast<double>(i);
  Rgb c;
  for (int k = 0; k < 3; ++k) {
    c[k] = static_cast<uint8_t>(kRamp[i][k] + f * (kRamp[i + 1][k] - kRamp[i][k]));
  }
  return c;
}

// The top view being painted: world (x, y) to pixels, row 0 at max y.
struct View {
  client::BoundingBox box;
  double pixel_m = 0.0;
  Eigen::Vector2d Px(double x, double y) const {
    return {(x - box.min.x()) / pixel_m, (box.max.y() - y) / pixel_m};
  }
};

struct Drawn {
  size_t points = 0, planes = 0, mesh_triangles = 0, objects = 0;
  std::set<std::string> layers;
};

// The floor's height (the floor plane with most inliers at the box centre; else the box bottom)
// and the lowest ceiling's (+inf when none).
struct Levels {
  double floor_z = 0.0;
  double ceiling_z = INFINITY;
  bool floor_found = false;
};

double PlaneZ(const core::StructurePlane& p, const Eigen::Vector3d& at) {
  const Eigen::Vector4d& c = p.coefficients;
  return -(c.x() * at.x() + c.y() * at.y() + c.w()) / c.z();
}

Levels FindLevels(const core::HybridMap& map, const client::BoundingBox& box) {
  Levels levels;
  levels.floor_z = box.min.z();
  const Eigen::Vector3d centre = 0.5 * (box.min + box.max);
  size_t best = 0;
  for (const core::StructurePlane& p : map.planes) {
    if (std::abs(p.coefficients.z()) < 0.5) continue;
    if (p.kind == core::PlaneKind::kFloor && p.inliers.size() >= best) {
      best = p.inliers.size();
      levels.floor_z = PlaneZ(p, centre);
      levels.floor_found = true;
    } else if (p.kind == core::PlaneKind::kCeiling) {
      levels.ceiling_z = std::min(levels.ceiling_z, PlaneZ(p, centre));
    }
  }
  return levels;
}

std::vector<Eigen::Vector2d> Outline(const core::StructurePlane& p, const View& view) {
  std::vector<Eigen::Vector2d> out;
  for (const Eigen::Vector3f& v : p.outline) out.push_back(view.Px(v.x(), v.y()));
  return out;
}

void PaintFloors(const core::HybridMap& map, const View& view, Raster* r, Drawn* drawn) {
  for (const core::StructurePlane& p : map.planes) {
    if (p.kind != core::PlaneKind::kFloor) continue;
    r->FillPolygon(Outline(p, view), kFloor);
    ++drawn->planes;
    drawn->layers.insert("floor");
  }
}

// Walls as their inlier points, ceilings as outlines (they would hide everything seen from above).
void PaintWallsAndCeilings(const core::HybridMap& map, const View& view, Raster* r, Drawn* drawn) {
  for (const core::StructurePlane& p : map.planes) {
    if (p.kind == core::PlaneKind::kFloor) continue;
    ++drawn->planes;
    if (p.kind == core::PlaneKind::kCeiling) {
      const std::vector<Eigen::Vector2d> outline = Outline(p, view);
      for (size_t i = 0; i < outline.size(); ++i) {
        r->Line(outline[i], outline[(i + 1) % outline.size()], kCeiling);
      }
      drawn->layers.insert("ceiling");
      continue;
    }
    for (const Eigen::Vector3f& v : p.inliers) {
      const Eigen::Vector2d px = view.Px(v.x(), v.y());
      r->FillRect(static_cast<int>(px.x()), static_cast<int>(px.y()), static_cast<int>(px.x()) + 1,
                  static_cast<int>(px.y()) + 1, kWall);
    }
    drawn->layers.insert("wall");
  }
}

void PaintMeshes(const core::HybridMap& map, const View& view, Raster* r, Drawn* drawn) {
  for (const core::TriangleMesh& m : map.meshes) {
    for (const Eigen::Vector3i& t : m.triangles) {
      const Eigen::Vector3f& a = m.vertices[t[0]];
      const Eigen::Vector3f& b = m.vertices[t[1]];
      const Eigen::Vector3f& c = m.vertices[t[2]];
      r->FillTriangle(view.Px(a.x(), a.y()), view.Px(b.x(), b.y()), view.Px(c.x(), c.y()), kMesh);
      ++drawn->mesh_triangles;
    }
  }
  if (!map.meshes.empty()) drawn->layers.insert("mesh");
}

// Each object as its footprint (the model's box turned by its yaw about its box centre) and its
// class as a label beside it.
void PaintObjects(const core::HybridMap& map, const View& view, Raster* r, Drawn* drawn) {
  for (const core::ObjectInstance& o : map.objects) {
    const Eigen::Vector3d x_axis = o.pose.rotation * Eigen::Vector3d::UnitX();
    const double yaw = std::atan2(x_axis.y(), x_axis.x());
    const Eigen::Vector2d centre = 0.5 * (o.bbox_min + o.bbox_max).head<2>();
    const Eigen::Rotation2Dd turn(yaw);
    std::vector<Eigen::Vector2d> corners;
    for (const auto& [sx, sy] : {std::pair{-1, -1}, {1, -1}, {1, 1}, {-1, 1}}) {
      const Eigen::Vector2d local(0.5 * sx * o.size.x(), 0.5 * sy * o.size.y());
      const Eigen::Vector2d world = centre + turn * local;
      corners.push_back(view.Px(world.x(), world.y()));
    }
    for (size_t i = 0; i < corners.size(); ++i)
      r->Line(corners[i], corners[(i + 1) % 4], kObject, 2);
    const Eigen::Vector2d label = view.Px(centre.x(), centre.y());
    r->Text(static_cast<int>(label.x()) + 4, static_cast<int>(label.y()) - 6, o.class_name, kInk);
    ++drawn->objects;
  }
  if (!map.objects.empty()) drawn->layers.insert("object");
}

// The points of the points layer that are not floor or ceiling, by height above the floor; the
// highest point of a pixel wins.
void PaintPoints(const core::PointCloud& cloud, const View& view, const Levels& levels,
                 std::vector<float>* top, Raster* r, Drawn* drawn) {
  for (const Eigen::Vector3f& p : cloud.points) {
    const double above = p.z() - levels.floor_z;
    if ((levels.floor_found && std::abs(above) < kStructureBandM) ||
        p.z() > levels.ceiling_z - kStructureBandM || p.z() < view.box.min.z() ||
        p.z() > view.box.max.z()) {
      continue;
    }
    const Eigen::Vector2d px = view.Px(p.x(), p.y());
    if (px.x() < 0 || px.y() < 0 || px.x() >= r->width() || px.y() >= r->height()) continue;
    const size_t i = static_cast<size_t>(px.y()) * r->width() + static_cast<size_t>(px.x());
    if (p.z() < (*top)[i]) continue;
    (*top)[i] = p.z();
    r->Set(static_cast<int>(px.x()), static_cast<int>(px.y()), RampColour(above));
    ++drawn->points;
  }
  drawn->layers.insert("points");
}

// The points layer at `version` (the hybrid layers' resolved version) inside the view.
void PaintPointsLayer(client::Client& client, const RenderArgs& args, int64_t version,
                      const View& view, const Levels& levels, Raster* r, Drawn* drawn) {
  client::TileQuery query;
  query.map_id = args.map_id;
  query.bbox = view.box;
  query.lod = args.lod;
  query.version = version;
  query.layer = core::Layer::kPoints;
  absl::StatusOr<client::TileList> list = client.ListTiles(query);
  if (!list.ok()) Fail(list.status(), kExitFailure);
  std::vector<float> top(static_cast<size_t>(r->width()) * r->height(), -INFINITY);
  for (const client::TileInfo& t : list->tiles) {
    absl::StatusOr<client::Tile> tile = client.GetTile(args.map_id, t.key, list->version);
    if (!tile.ok()) Fail(tile.status(), kExitFailure);
    for (const client::TilePartData& part : tile->parts) {
      absl::StatusOr<core::PointCloud> cloud = core::DecodeDraco(part.data, {});
      if (!cloud.ok()) {
        Fail(absl::DataLossError(
                 absl::StrCat("tile ", t.key.ToString(), ": ", cloud.status().message())),
             kExitFailure);
      }
      PaintPoints(*cloud, view, levels, &top, r, drawn);
    }
  }
}

// A scale bar of a round length (1, 2 or 5 × 10^k m) near a fifth of the image's width.
void PaintScaleBar(const View& view, int width, int x, int y, Raster* r) {
  const double target_m = std::max(width / 5.0 * view.pixel_m, 1e-3);
  const double decade = std::pow(10.0, std::floor(std::log10(target_m)));
  double length = decade;
  for (const double f : {2.0, 5.0}) {
    if (f * decade <= target_m) length = f * decade;
  }
  const int px = std::max(1, static_cast<int>(std::lround(length / view.pixel_m)));
  r->FillRect(x, y + 4, x + px, y + 7, kInk);
  r->FillRect(x, y, x + 1, y + 11, kInk);
  r->FillRect(x + px - 1, y, x + px, y + 11, kInk);
  r->Text(x + px + 6, y + 1, absl::StrFormat("%g m", length), kInk);
}

// The legend strip under the map: a swatch and a name per layer drawn, the height ramp, the
// scale bar.
Raster Legend(const View& view, uint32_t width, const Drawn& drawn) {
  const int row = Raster::TextHeight() + 6;
  Raster legend(std::max<uint32_t>(width, 420), static_cast<uint32_t>(3 * row + 2 * kLegendPadding),
                kWhite);
  int x = kLegendPadding, y = kLegendPadding;
  const std::vector<std::pair<std::string, Rgb>> entries = {{"floor", kFloor},
                                                            {"wall", kWall},
                                                            {"ceiling", kCeiling},
                                                            {"mesh", kMesh},
                                                            {"object", kObject}};
  for (const auto& [name, colour] : entries) {
    if (drawn.layers.count(name) == 0) continue;
    legend.FillRect(x, y, x + 10, y + 10, colour);
    x += 14 + legend.Text(x + 14, y + 1, name, kInk) + 10;
  }
  y += row;
  x = kLegendPadding;
  if (drawn.layers.count("points") > 0) {
    x += legend.Text(x, y + 1, "points, height above floor: 0 m", kInk) + 6;
    for (int i = 0; i < 100; ++i) legend.FillRect(x + i, y, x + i, y + 10, RampColour(i / 50.0));
    legend.Text(x + 106, y + 1, absl::StrFormat("%g m", kRampTopM), kInk);
  }
  PaintScaleBar(view, static_cast<int>(width), kLegendPadding, y + row, &legend);
  return legend;
}

// --bbox, else the map's bounds; ends the command when the map is empty.
client::BoundingBox RenderBox(const RenderArgs& args, const client::MapInfo& info) {
  if (!args.bbox.empty()) {
    absl::StatusOr<client::BoundingBox> box = ParseBox(args.bbox);
    if (!box.ok()) Fail(box.status(), kExitBadArguments);
    return *box;
  }
  if (info.bounds_empty()) {
    Fail(absl::NotFoundError(absl::StrCat("map ", args.map_id, " is empty; nothing to render")),
         kExitFailure);
  }
  return client::BoundingBox{info.bounds_min, info.bounds_max};
}

// The view over `box`: pixels of --pixel, coarser when --max-pixels needs it.
View ViewOver(const client::BoundingBox& box, const RenderArgs& args) {
  const Eigen::Vector3d extent = box.max - box.min;
  View view{box, std::max(args.pixel_m, std::max(extent.x(), extent.y()) / args.max_pixels)};
  return view;
}

void PrintRendered(const RenderArgs& args, const Raster& r, const View& view, int64_t version,
                   const Levels& levels, const Drawn& drawn) {
  if (args.json) {
    std::cout << nlohmann::json{{"map_id", args.map_id},
                                {"version", version},
                                {"width", r.width()},
                                {"height", r.height()},
                                {"pixel_m", view.pixel_m},
                                {"floor_z", levels.floor_found ? nlohmann::json(levels.floor_z)
                                                               : nlohmann::json(nullptr)},
                                {"points_drawn", drawn.points},
                                {"planes_drawn", drawn.planes},
                                {"mesh_triangles_drawn", drawn.mesh_triangles},
                                {"objects_drawn", drawn.objects},
                                {"legend", drawn.layers},
                                {"png", args.out}}
                     .dump(2)
              << "\n";
    return;
  }
  std::cout << absl::StrFormat(
      "rendered map %s at version %d: %d x %d px of %g m (legend and scale bar below): %d points, "
      "%d planes, %d mesh triangles, %d objects -> %s\n",
      args.map_id, version, r.width(), r.height(), view.pixel_m, drawn.points, drawn.planes,
      drawn.mesh_triangles, drawn.objects, args.out);
}

void Render(const RenderArgs& args) {
  if (absl::Status s = CheckId("map id", args.map_id, false); !s.ok()) Fail(s, kExitBadArguments);
  std::set<std::string> layers(args.layers.begin(), args.layers.end());
  if (layers.empty()) layers = {"points", "structure", "objects", "meshes"};
  client::Client client(client::CreateChannel(args.server));
  absl::StatusOr<client::MapInfo> info = client.GetMapInfo(args.map_id);
  if (!info.ok()) Fail(info.status(), kExitFailure);
  const View view = ViewOver(RenderBox(args, *info), args);
  const Eigen::Vector3d extent = view.box.max - view.box.min;
  Raster r(static_cast<uint32_t>(std::max(1.0, std::ceil(extent.x() / view.pixel_m))),
           static_cast<uint32_t>(std::max(1.0, std::ceil(extent.y() / view.pixel_m))), kWhite);
  // The hybrid layers at the version asked (0: latest, resolved by the first answer); the floor
  // and ceilings are needed to colour the points even when the structure is not drawn.
  absl::StatusOr<FetchedHybridMap> hybrid =
      FetchHybridLayers(client, args.map_id, args.version,
                        {core::Layer::kStructure, core::Layer::kObjects, core::Layer::kMeshes});
  if (!hybrid.ok()) Fail(hybrid.status(), kExitFailure);
  const Levels levels = FindLevels(hybrid->map, view.box);
  Drawn drawn;
  if (layers.count("structure") > 0) PaintFloors(hybrid->map, view, &r, &drawn);
  if (layers.count("points") > 0) {
    PaintPointsLayer(client, args, hybrid->version, view, levels, &r, &drawn);
  }
  if (layers.count("structure") > 0) PaintWallsAndCeilings(hybrid->map, view, &r, &drawn);
  if (layers.count("meshes") > 0) PaintMeshes(hybrid->map, view, &r, &drawn);
  if (layers.count("objects") > 0) PaintObjects(hybrid->map, view, &r, &drawn);
  r.AppendBelow(Legend(view, r.width(), drawn), kWhite);
  if (absl::Status s = r.WritePng(args.out); !s.ok()) Fail(s, kExitFailure);
  PrintRendered(args, r, view, hybrid->version, levels, drawn);
}

}  // namespace

void AddRenderCommand(CLI::App& app) {
  auto args = std::make_shared<RenderArgs>();
  CLI::App* render = app.add_subcommand(
      "render",
      "top-down PNG of the map coloured by layer (structure by kind, objects as labelled "
      "footprints, meshes, the remaining points by height above the floor), legend, scale bar");
  AddServerOption(*render, &args->server);
  render->add_option("map", args->map_id, "map id")->required();
  render->add_option("--version", args->version, "map version (0: latest)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  render->add_option("--bbox", args->bbox, "minx,miny,minz,maxx,maxy,maxz in metres");
  render
      ->add_option("--layer", args->layers,
                   "layer to draw (repeat; default points, structure, objects, meshes)")
      ->check(CLI::IsMember({"points", "structure", "objects", "meshes"}));
  render->add_option("--pixel", args->pixel_m, "pixel edge, metres")->capture_default_str();
  render->add_option("--max-pixels", args->max_pixels, "longest side at most, pixels")
      ->check(CLI::Range(16, 16384))
      ->capture_default_str();
  render->add_option("--lod", args->lod, "level of detail 0..3 of the points")
      ->check(CLI::Range(0, core::kLodCount - 1));
  render->add_option("--out", args->out, "output PNG")->required();
  render->add_flag("--json", args->json, "print JSON");
  render->callback([args] { Render(*args); });
}

}  // namespace hybridmap::cli
