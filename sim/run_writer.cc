#include "sim/run_writer.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "absl/strings/str_cat.h"
#include "io/scan_io.h"
#include "nlohmann/json.hpp"

namespace hybridmap::sim {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr char kLabelsDir[] = "labels";

absl::Status WriteText(const fs::path& path, const std::string& text) {
  return WriteTextFile(path.string(), text);
}

// Sizes come from float metadata: printed to 0.01 mm, not as 0.4000000059604645.
double Round(float v) { return std::round(static_cast<double>(v) * 1e5) / 1e5; }

// The planar laser's scans as their own upload directory (scans, poses.txt, extrinsic.txt,
// groundtruth.txt), at the same time stamps as the main sensor's.
absl::Status WriteLaserRun(Simulator& simulator, const fs::path& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec)
    return absl::InternalError(absl::StrCat("cannot create ", dir.string(), ": ", ec.message()));
  std::vector<io::StampedPose> odometry, truth;
  for (int i = 0; i < simulator.num_scans(); ++i) {
    absl::StatusOr<SimulatedScan> scan = simulator.LaserScan(i);
    if (!scan.ok()) return scan.status();
    if (absl::Status s = io::WriteScanFile((dir / ScanFileName(i)).string(), scan->cloud); !s.ok())
      return s;
    odometry.push_back({scan->stamp_ns, scan->odometry});
    truth.push_back({scan->stamp_ns, scan->truth});
  }
  if (absl::Status s = io::WriteTumFile((dir / "poses.txt").string(), odometry); !s.ok()) return s;
  if (absl::Status s = io::WriteTumFile((dir / "groundtruth.txt").string(), truth); !s.ok())
    return s;
  return io::WriteExtrinsicFile((dir / "extrinsic.txt").string(), simulator.laser_extrinsic());
}

// Every scan of the main sensor as dir/<scan file> with its labels as labels_dir/<label file>;
// their odometry and true poses appended. Returns the points written.
absl::StatusOr<size_t> WriteScans(Simulator& simulator, const fs::path& dir,
                                  const fs::path& labels_dir,
                                  std::vector<io::StampedPose>* odometry,
                                  std::vector<io::StampedPose>* truth) {
  static_assert(sizeof(int32_t) == 4, "labels are int32");
  size_t points = 0;
  for (int i = 0; i < simulator.num_scans(); ++i) {
    absl::StatusOr<SimulatedScan> scan = simulator.Scan(i);
    if (!scan.ok()) return scan.status();
    const std::string path = (dir / ScanFileName(i)).string();
    if (absl::Status s = io::WriteScanFile(path, scan->cloud); !s.ok()) return s;
    const std::string labels(reinterpret_cast<const char*>(scan->labels.data()),
                             sizeof(int32_t) * scan->labels.size());
    if (absl::Status s = WriteText(labels_dir / LabelFileName(i), labels); !s.ok()) return s;
    odometry->push_back({scan->stamp_ns, scan->odometry});
    truth->push_back({scan->stamp_ns, scan->truth});
    points += scan->cloud.size();
  }
  return points;
}

// labels/surfaces.json: what the label values mean.
json LabelsLegend(const Simulator& simulator) {
  json surfaces = json::array();
  for (const std::string& id : simulator.surface_ids()) surfaces.push_back(id);
  return {{"labels", "int32 little-endian, one per point of the scan file, same order"},
          {"surfaces", surfaces},
          {"noise", kLabelNoise},
          {"mixed_pixel", kLabelMixedPixel}};
}

// simulation.json: how the run was made.
json SimulationInfo(const Simulator& simulator, const SimulationOptions& options,
                    const std::string& scene_path, size_t points) {
  json info;
  info["format"] = "hybridmap.simulation";
  info["version"] = 1;
  info["scene"] = fs::path(scene_path).filename().string();
  info["sensor"] = SensorTypeName(options.sensor);
  info["mode"] = options.mode == RunMode::kStopAndScan ? "stop_and_scan" : "continuous";
  info["seed"] = options.seed;
  info["robot"] = options.robot;
  info["scans"] = simulator.num_scans();
  info["points"] = points;
  info["people"] = options.people;
  info["odom_frame"] = OdometryOriginName(options.odom_origin);
  info["route"] = {{"start_at_m", options.start_at_m},
                   {"reverse", options.reverse},
                   {"length_m", options.length_m},
                   {"route_length_m", simulator.motion().path().length_m()}};
  info["odometry"] = {{"scale_error", options.odometry.scale_error},
                      {"yaw_drift_rad_per_m", options.odometry.yaw_drift_rad_per_m},
                      {"trans_noise_m_per_sqrt_m", options.odometry.trans_noise_m_per_sqrt_m},
                      {"yaw_noise_rad_per_sqrt_m", options.odometry.yaw_noise_rad_per_sqrt_m}};
  if (options.odometry.slip_every_m > 0.0) {  // a run with wheel slips says so
    info["odometry"]["slip_every_m"] = options.odometry.slip_every_m;
    info["odometry"]["slip_m"] = options.odometry.slip_m;
    info["odometry"]["slip_rad"] = options.odometry.slip_rad;
  }
  if (options.mode == RunMode::kContinuous) info["rate_hz"] = options.rate_hz;
  if (simulator.has_planar_laser()) info["planar_laser"] = kLaserDir;
  return info;
}

}  // namespace

absl::Status WriteTextFile(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << text;
  if (!out.good()) return absl::InternalError(absl::StrCat("cannot write ", path));
  return absl::OkStatus();
}

std::string ScanFileName(int index) {
  char name[32];
  std::snprintf(name, sizeof(name), "scan_%06d.pcd", index + 1);
  return name;
}

std::string LabelFileName(int index) {
  char name[32];
  std::snprintf(name, sizeof(name), "scan_%06d.labels", index + 1);
  return name;
}

std::string ObjectsJson(const std::vector<ObjectTruth>& objects) {
  json array = json::array();
  for (const ObjectTruth& o : objects) {
    json j;
    j["id"] = o.id;
    j["model_id"] = o.model_id;
    j["class"] = o.class_name;
    j["in_library"] = o.in_library;
    j["pose"] = {{"x", o.position.x()},  {"y", o.position.y()},  {"z", o.position.z()},
                 {"qx", o.rotation.x()}, {"qy", o.rotation.y()}, {"qz", o.rotation.z()},
                 {"qw", o.rotation.w()}};
    j["size"] = {Round(o.size_m.x()), Round(o.size_m.y()), Round(o.size_m.z())};
    array.push_back(j);
  }
  return array.dump(1) + "\n";
}

std::string PeopleJson(const Simulator& simulator) {
  json array = json::array();
  for (const Person& person : simulator.people()) {
    json track = json::array();
    for (int i = 0; i < simulator.num_scans(); ++i) {
      const Eigen::Vector2d p = PersonPosition(person, simulator.time_s(i));
      track.push_back({{"t_ns", simulator.stamp_ns(i)}, {"x", p.x()}, {"y", p.y()}});
    }
    array.push_back({{"id", person.id},
                     {"radius_m", person.radius_m},
                     {"height_m", person.height_m},
                     {"track", track}});
  }
  return array.dump(1) + "\n";
}

absl::Status WriteRun(Simulator& simulator, const SimulationOptions& options,
                      const std::string& scene_path, const std::string& out_dir) {
  std::error_code ec;
  fs::create_directories(out_dir, ec);
  if (ec) return absl::InternalError(absl::StrCat("cannot create ", out_dir, ": ", ec.message()));
  const fs::path labels_dir = fs::path(out_dir) / kLabelsDir;
  fs::create_directories(labels_dir, ec);
  if (ec) return absl::InternalError(absl::StrCat("cannot create ", labels_dir.string()));
  const fs::path dir(out_dir);
  std::vector<io::StampedPose> odometry, truth;
  absl::StatusOr<size_t> points = WriteScans(simulator, dir, labels_dir, &odometry, &truth);
  if (!points.ok()) return points.status();
  if (absl::Status s = io::WriteTumFile((dir / "poses.txt").string(), odometry); !s.ok()) return s;
  if (absl::Status s = io::WriteTumFile((dir / "groundtruth.txt").string(), truth); !s.ok())
    return s;
  if (absl::Status s =
          io::WriteExtrinsicFile((dir / "extrinsic.txt").string(), simulator.extrinsic());
      !s.ok()) {
    return s;
  }
  if (absl::Status s = WriteText(dir / "objects.json", ObjectsJson(simulator.objects())); !s.ok()) {
    return s;
  }
  if (absl::Status s =
          WriteText(labels_dir / "surfaces.json", LabelsLegend(simulator).dump(1) + "\n");
      !s.ok()) {
    return s;
  }
  if (!simulator.people().empty()) {
    if (absl::Status s = WriteText(dir / "people.json", PeopleJson(simulator)); !s.ok()) return s;
  }
  if (simulator.has_planar_laser()) {
    if (absl::Status s = WriteLaserRun(simulator, dir / kLaserDir); !s.ok()) return s;
  }
  if (!scene_path.empty()) {
    fs::copy_file(scene_path, dir / fs::path(scene_path).filename(),
                  fs::copy_options::overwrite_existing, ec);
    if (ec)
      return absl::InternalError(absl::StrCat("cannot copy ", scene_path, ": ", ec.message()));
  }
  return WriteText(dir / "simulation.json",
                   SimulationInfo(simulator, options, scene_path, *points).dump(2) + "\n");
}

}  // namespace hybridmap::sim
