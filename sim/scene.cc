#include "sim/scene.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <set>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "core/file_io.h"
#include "nlohmann/json.hpp"

namespace hybridmap::sim {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr double kDegToRad = M_PI / 180.0;
constexpr int kPersonSides = 8;

// Thrown inside the parser only; turned into INVALID_ARGUMENT at its boundary.
struct SceneError {
  std::string message;
};

[[noreturn]] void Fail(const std::string& where, const std::string& what) {
  throw SceneError{absl::StrCat(where, ": ", what)};
}

void CheckKeys(const json& j, const std::string& where, const std::set<std::string>& required,
               const std::set<std::string>& optional = {}) {
  if (!j.is_object()) Fail(where, "must be an object");
  for (const auto& [key, value] : j.items()) {
    if (!required.count(key) && !optional.count(key)) {
      std::vector<std::string> known(required.begin(), required.end());
      known.insert(known.end(), optional.begin(), optional.end());
      Fail(where,
           absl::StrCat("unknown key '", key, "' (known: ", absl::StrJoin(known, ", "), ")"));
    }
  }
  for (const std::string& key : required) {
    if (!j.contains(key)) Fail(where, absl::StrCat("missing key '", key, "'"));
  }
}

double Number(const json& j, const std::string& where) {
  if (!j.is_number()) Fail(where, "must be a number");
  const double v = j.get<double>();
  if (!std::isfinite(v)) Fail(where, "must be finite");
  return v;
}

double Positive(const json& j, const std::string& where) {
  const double v = Number(j, where);
  if (v <= 0.0) Fail(where, "must be > 0");
  return v;
}

std::string String(const json& j, const std::string& where) {
  if (!j.is_string() || j.get<std::string>().empty()) Fail(where, "must be a non-empty string");
  return j.get<std::string>();
}

Eigen::Vector2d Point2(const json& j, const std::string& where) {
  if (!j.is_array() || j.size() != 2) Fail(where, "must be [x, y]");
  return Eigen::Vector2d(Number(j[0], where + "[0]"), Number(j[1], where + "[1]"));
}

std::vector<Eigen::Vector2d> Path(const json& j, const std::string& where) {
  if (!j.is_array() || j.size() < 2) Fail(where, "must be an array of at least two [x, y]");
  std::vector<Eigen::Vector2d> path;
  for (size_t i = 0; i < j.size(); ++i)
    path.push_back(Point2(j[i], absl::StrCat(where, "[", i, "]")));
  return path;
}

Wall ParseWall(const json& j, const std::string& where) {
  CheckKeys(j, where, {"from", "to", "height_m"}, {"thickness_m", "openings"});
  Wall w;
  w.from = Point2(j["from"], where + ".from");
  w.to = Point2(j["to"], where + ".to");
  w.height_m = Positive(j["height_m"], where + ".height_m");
  if (j.contains("thickness_m")) w.thickness_m = Positive(j["thickness_m"], where + ".thickness_m");
  const double length = (w.to - w.from).norm();
  if (length < 1e-3) Fail(where, "has zero length");
  if (j.contains("openings")) {
    if (!j["openings"].is_array()) Fail(where + ".openings", "must be an array");
    double end_of_previous = 0.0;
    for (size_t i = 0; i < j["openings"].size(); ++i) {
      const std::string ow = absl::StrCat(where, ".openings[", i, "]");
      const json& o = j["openings"][i];
      CheckKeys(o, ow, {"at_m", "width_m"}, {"height_m"});
      WallOpening op;
      op.at_m = Number(o["at_m"], ow + ".at_m");
      op.width_m = Positive(o["width_m"], ow + ".width_m");
      if (o.contains("height_m")) op.height_m = Positive(o["height_m"], ow + ".height_m");
      if (op.at_m < end_of_previous || op.at_m + op.width_m > length) {
        Fail(ow, absl::StrCat("must lie within the wall (length ", length,
                              " m) after the previous opening"));
      }
      if (op.height_m > w.height_m) Fail(ow, "is higher than the wall");
      end_of_previous = op.at_m + op.width_m;
      w.openings.push_back(op);
    }
  }
  return w;
}

// root[key], which must be an array.
const json& ArrayAt(const json& root, const char* key, const std::string& what) {
  if (!root[key].is_array()) Fail(absl::StrCat(what, ".", key), "must be an array");
  return root[key];
}

void CheckFormat(const json& root, const std::string& what) {
  if (root["format"] != kSceneFormat)
    Fail(what + ".format", absl::StrCat("must be \"", kSceneFormat, "\""));
  if (!root["version"].is_number_integer() || root["version"].get<int>() != kSceneFormatVersion) {
    Fail(what + ".version", absl::StrCat("must be ", kSceneFormatVersion,
                                         " (this build reads version ", kSceneFormatVersion, ")"));
  }
}

// models_dir (default "models"), relative to the scene file's directory unless absolute.
std::string ModelsDir(const json& root, const std::string& base_dir, const std::string& what) {
  const std::string models = root.contains("models_dir")
                                 ? String(root["models_dir"], what + ".models_dir")
                                 : std::string("models");
  return fs::path(models).is_absolute() ? models
                                        : (fs::path(base_dir) / models).lexically_normal().string();
}

CeilingRegion ParseCeiling(const json& c, const std::string& w) {
  CheckKeys(c, w, {"min", "max", "height_m"}, {"name"});
  CeilingRegion region;
  if (c.contains("name")) region.name = String(c["name"], w + ".name");
  region.min = Point2(c["min"], w + ".min");
  region.max = Point2(c["max"], w + ".max");
  region.height_m = Positive(c["height_m"], w + ".height_m");
  if ((region.max.array() <= region.min.array()).any()) Fail(w, "max must exceed min");
  return region;
}

// An object; its id must not be in `ids` yet (it is added).
PlacedObject ParseObject(const json& o, const std::string& w, std::set<std::string>* ids) {
  CheckKeys(o, w, {"id", "model", "x", "y"}, {"z", "yaw_deg"});
  PlacedObject p;
  p.id = String(o["id"], w + ".id");
  if (!ids->insert(p.id).second) Fail(w + ".id", absl::StrCat("duplicate id '", p.id, "'"));
  p.model_id = String(o["model"], w + ".model");
  p.position = Eigen::Vector3d(Number(o["x"], w + ".x"), Number(o["y"], w + ".y"),
                               o.contains("z") ? Number(o["z"], w + ".z") : 0.0);
  p.yaw_rad = o.contains("yaw_deg") ? Number(o["yaw_deg"], w + ".yaw_deg") * kDegToRad : 0.0;
  return p;
}

Person ParsePerson(const json& o, const std::string& w) {
  CheckKeys(o, w, {"id", "path"}, {"speed_m_s", "radius_m", "height_m"});
  Person p;
  p.id = String(o["id"], w + ".id");
  p.path = Path(o["path"], w + ".path");
  if (o.contains("speed_m_s")) p.speed_m_s = Positive(o["speed_m_s"], w + ".speed_m_s");
  if (o.contains("radius_m")) p.radius_m = Positive(o["radius_m"], w + ".radius_m");
  if (o.contains("height_m")) p.height_m = Positive(o["height_m"], w + ".height_m");
  return p;
}

// The robot's path and its extra paths into `s`.
void ParseRobot(const json& robot, const std::string& what, Scene* s) {
  CheckKeys(robot, what + ".robot", {"path"}, {"extra_paths"});
  s->robot_path = Path(robot["path"], what + ".robot.path");
  if (robot.contains("extra_paths")) {
    if (!robot["extra_paths"].is_array()) Fail(what + ".robot.extra_paths", "must be an array");
    for (size_t i = 0; i < robot["extra_paths"].size(); ++i) {
      s->extra_robot_paths.push_back(
          Path(robot["extra_paths"][i], absl::StrCat(what, ".robot.extra_paths[", i, "]")));
    }
  }
}

// Everything that moves or stands must be on the floor.
void CheckOnFloor(const Scene& s, const std::string& what) {
  auto inside = [&s](const Eigen::Vector2d& p) {
    return (p.array() >= s.floor_min.array()).all() && (p.array() <= s.floor_max.array()).all();
  };
  auto check_path = [&](const std::vector<Eigen::Vector2d>& path, const std::string& where) {
    for (size_t i = 0; i < path.size(); ++i) {
      if (!inside(path[i])) Fail(absl::StrCat(where, "[", i, "]"), "is outside the floor");
    }
  };
  check_path(s.robot_path, what + ".robot.path");
  for (size_t k = 0; k < s.extra_robot_paths.size(); ++k) {
    check_path(s.extra_robot_paths[k], absl::StrCat(what, ".robot.extra_paths[", k, "]"));
  }
  for (size_t i = 0; i < s.people.size(); ++i) {
    check_path(s.people[i].path, absl::StrCat(what, ".people[", i, "].path"));
  }
  for (size_t i = 0; i < s.objects.size(); ++i) {
    if (!inside(s.objects[i].position.head<2>())) {
      Fail(absl::StrCat(what, ".objects[", i, "]"), "is outside the floor");
    }
  }
}

Scene ParseSceneJson(const json& root, const std::string& base_dir, const std::string& what) {
  CheckKeys(root, what,
            {"format", "version", "name", "floor", "ceilings", "walls", "objects", "robot"},
            {"models_dir", "people", "description"});
  CheckFormat(root, what);
  Scene s;
  s.name = String(root["name"], what + ".name");
  s.models_dir = ModelsDir(root, base_dir, what);
  const json& floor = root["floor"];
  CheckKeys(floor, what + ".floor", {"min", "max"});
  s.floor_min = Point2(floor["min"], what + ".floor.min");
  s.floor_max = Point2(floor["max"], what + ".floor.max");
  if ((s.floor_max.array() <= s.floor_min.array()).any())
    Fail(what + ".floor", "max must exceed min");
  const json& ceilings = ArrayAt(root, "ceilings", what);
  for (size_t i = 0; i < ceilings.size(); ++i) {
    s.ceilings.push_back(ParseCeiling(ceilings[i], absl::StrCat(what, ".ceilings[", i, "]")));
  }
  const json& walls = ArrayAt(root, "walls", what);
  for (size_t i = 0; i < walls.size(); ++i) {
    s.walls.push_back(ParseWall(walls[i], absl::StrCat(what, ".walls[", i, "]")));
  }
  std::set<std::string> ids;
  const json& objects = ArrayAt(root, "objects", what);
  for (size_t i = 0; i < objects.size(); ++i) {
    s.objects.push_back(ParseObject(objects[i], absl::StrCat(what, ".objects[", i, "]"), &ids));
  }
  if (root.contains("people")) {
    if (!root["people"].is_array()) Fail(what + ".people", "must be an array");
    for (size_t i = 0; i < root["people"].size(); ++i) {
      s.people.push_back(ParsePerson(root["people"][i], absl::StrCat(what, ".people[", i, "]")));
    }
  }
  ParseRobot(root["robot"], what, &s);
  CheckOnFloor(s, what);
  return s;
}

void AddHorizontalQuad(const Eigen::Vector2d& min, const Eigen::Vector2d& max, double z,
                       bool facing_up, TriangleMesh* mesh) {
  const int o = static_cast<int>(mesh->vertices.size());
  const float zf = static_cast<float>(z);
  mesh->vertices.emplace_back(min.x(), min.y(), zf);
  mesh->vertices.emplace_back(max.x(), min.y(), zf);
  mesh->vertices.emplace_back(max.x(), max.y(), zf);
  mesh->vertices.emplace_back(min.x(), max.y(), zf);
  if (facing_up) {
    mesh->triangles.emplace_back(o, o + 1, o + 2);
    mesh->triangles.emplace_back(o, o + 2, o + 3);
  } else {
    mesh->triangles.emplace_back(o, o + 2, o + 1);
    mesh->triangles.emplace_back(o, o + 3, o + 2);
  }
}

// Appends a wall piece from s0 to s1 along the wall (plus the half-thickness end caps at the
// wall's ends so corners close), between heights z0 and z1.
void AddWallPiece(const Wall& wall, double s0, double s1, double z0, double z1,
                  TriangleMesh* mesh) {
  const Eigen::Vector2d d = (wall.to - wall.from).normalized();
  const double angle = std::atan2(d.y(), d.x());
  Eigen::Isometry3f t = Eigen::Isometry3f::Identity();
  t.translate(
      Eigen::Vector3f(static_cast<float>(wall.from.x()), static_cast<float>(wall.from.y()), 0.0f));
  t.rotate(Eigen::AngleAxisf(static_cast<float>(angle), Eigen::Vector3f::UnitZ()));
  TriangleMesh box;
  const float h = static_cast<float>(0.5 * wall.thickness_m);
  box.AddBox(Eigen::Vector3f(static_cast<float>(s0), -h, static_cast<float>(z0)),
             Eigen::Vector3f(static_cast<float>(s1), h, static_cast<float>(z1)));
  mesh->Append(box, t);
}

}  // namespace

absl::StatusOr<Scene> ParseScene(const std::string& json_text, const std::string& base_dir,
                                 const std::string& what) {
  json root = json::parse(json_text, nullptr, /*allow_exceptions=*/false);
  if (root.is_discarded())
    return absl::InvalidArgumentError(absl::StrCat(what, ": not valid JSON"));
  try {
    return ParseSceneJson(root, base_dir, what);
  } catch (const SceneError& e) {
    return absl::InvalidArgumentError(e.message);
  } catch (const json::exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(what, ": ", e.what()));
  }
}

absl::StatusOr<Scene> LoadScene(const std::string& path) {
  const absl::StatusOr<std::string> text = core::ReadFile(path);
  if (!text.ok()) return absl::NotFoundError(absl::StrCat("cannot open scene file ", path));
  return ParseScene(*text, fs::path(path).parent_path().string(), path);
}

TriangleMesh BuildStructureMesh(const Scene& scene) {
  TriangleMesh mesh;
  AddHorizontalQuad(scene.floor_min, scene.floor_max, 0.0, /*facing_up=*/true, &mesh);
  for (const CeilingRegion& c : scene.ceilings) {
    AddHorizontalQuad(c.min, c.max, c.height_m, /*facing_up=*/false, &mesh);
  }
  for (const Wall& wall : scene.walls) {
    const double length = (wall.to - wall.from).norm();
    const double cap = 0.5 * wall.thickness_m;
    double start = -cap;
    for (const WallOpening& op : wall.openings) {
      if (op.at_m > start) AddWallPiece(wall, start, op.at_m, 0.0, wall.height_m, &mesh);
      if (op.height_m < wall.height_m) {
        AddWallPiece(wall, op.at_m, op.at_m + op.width_m, op.height_m, wall.height_m, &mesh);
      }
      start = op.at_m + op.width_m;
    }
    AddWallPiece(wall, start, length + cap, 0.0, wall.height_m, &mesh);
  }
  return mesh;
}

absl::StatusOr<SceneGeometry> BuildSceneGeometry(const Scene& scene,
                                                 const SurfaceReflectivity& reflectivity) {
  SceneGeometry geometry;
  geometry.surfaces.push_back(
      {Surface::Kind::kStructure, "structure", reflectivity.structure, BuildStructureMesh(scene)});
  std::map<std::string, Model> models;  // each model loaded once
  for (const PlacedObject& o : scene.objects) {
    auto it = models.find(o.model_id);
    if (it == models.end()) {
      absl::StatusOr<Model> model = LoadModel(scene.models_dir, o.model_id);
      if (!model.ok()) {
        return absl::Status(model.status().code(),
                            absl::StrCat("object '", o.id, "': ", model.status().message()));
      }
      it = models.emplace(o.model_id, std::move(*model)).first;
    }
    const Model& model = it->second;
    Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
    pose.translate(o.position);
    pose.rotate(Eigen::AngleAxisd(o.yaw_rad, Eigen::Vector3d::UnitZ()));
    Surface surface{Surface::Kind::kObject, o.id, reflectivity.furniture, {}};
    surface.mesh.Append(model.mesh, pose.cast<float>());
    geometry.surfaces.push_back(std::move(surface));
    geometry.objects.push_back({o.id, o.model_id, model.info.class_name, model.info.in_library,
                                o.position, Eigen::Quaterniond(pose.rotation()),
                                model.info.size_m});
  }
  return geometry;
}

Eigen::Vector2d PersonPosition(const Person& person, double t_s) {
  std::vector<double> cumulative = {0.0};
  for (size_t i = 1; i < person.path.size(); ++i) {
    cumulative.push_back(cumulative.back() + (person.path[i] - person.path[i - 1]).norm());
  }
  const double length = cumulative.back();
  if (length <= 0.0) return person.path.front();
  double s = std::fmod(person.speed_m_s * t_s, 2.0 * length);
  if (s > length) s = 2.0 * length - s;  // walking back
  for (size_t i = 1; i < person.path.size(); ++i) {
    if (s <= cumulative[i] || i + 1 == person.path.size()) {
      const double seg = cumulative[i] - cumulative[i - 1];
      const double a = seg > 0.0 ? (s - cumulative[i - 1]) / seg : 0.0;
      return person.path[i - 1] + std::clamp(a, 0.0, 1.0) * (person.path[i] - person.path[i - 1]);
    }
  }
  return person.path.back();
}

TriangleMesh PersonMesh(const Person& person, const Eigen::Vector2d& position) {
  TriangleMesh mesh;
  mesh.AddCylinder(
      Eigen::Vector3f(static_cast<float>(position.x()), static_cast<float>(position.y()), 0.0f),
      static_cast<float>(person.radius_m), static_cast<float>(person.height_m), kPersonSides);
  return mesh;
}

}  // namespace hybridmap::sim
