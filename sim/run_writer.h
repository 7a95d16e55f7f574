// Writes a simulated run as the directory `hybridmap upload` reads:
//   scan_000001.pcd ...   one binary PCD per scan, sensor frame, with intensity
//   poses.txt             TUM `t tx ty tz qx qy qz qw`, odometry map ← base
//   extrinsic.txt         `tx ty tz qx qy qz qw`, base ← sensor
//   groundtruth.txt       TUM, true map ← base, the same time stamps as poses.txt
//   objects.json          ground truth of every placed instance
//   <scene file name>     a copy of the scene
//   simulation.json       what produced the run (seed, sensor, mode, counts)
//   people.json           with moving people only: where each was at each scan's time stamp
//   labels/scan_000001.labels  per point of the scan file (same order): int32 LE surface index,
//                              -1 noise, -2 mixed pixel; labels/surfaces.json names the surfaces
//   laser/                with --planar-laser: the planar laser's run, itself an upload
//                         directory (scan_000001.pcd ..., poses.txt, extrinsic.txt,
//                         groundtruth.txt; the same time stamps), which `hybridmap upload DIR`
//                         interleaves with the main sensor's scans
#ifndef HYBRIDMAP_SIM_RUN_WRITER_H_
#define HYBRIDMAP_SIM_RUN_WRITER_H_

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "sim/scene.h"
#include "sim/simulation.h"

namespace hybridmap::sim {

// The planar laser's subdirectory of a run.
inline constexpr char kLaserDir[] = "laser";

// `scan_000001.pcd` for scan index 0.
std::string ScanFileName(int index);

// `scan_000001.labels` for scan index 0.
std::string LabelFileName(int index);

// objects.json: [{"id","model_id","class","in_library","pose":{x,y,z,qx,qy,qz,qw},"size":[w,d,h]}]
std::string ObjectsJson(const std::vector<ObjectTruth>& objects);

// people.json: [{"id","radius_m","height_m","track":[{"t_ns","x","y"}, ...]}], one track point
// per scan (the person's centre on the floor, map frame).
std::string PeopleJson(const Simulator& simulator);

// Writes `text` to `path` (truncating); INTERNAL when it cannot.
absl::Status WriteTextFile(const std::string& path, const std::string& text);

// Generates every scan of `simulator` and writes the run into `out_dir` (created if missing).
// `scene_path` is copied; `options` are recorded in simulation.json.
absl::Status WriteRun(Simulator& simulator, const SimulationOptions& options,
                      const std::string& scene_path, const std::string& out_dir);

}  // namespace hybridmap::sim

#endif  // HYBRIDMAP_SIM_RUN_WRITER_H_
