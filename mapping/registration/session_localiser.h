// Where a robot that does not know where it is stands in the map (ScanContext::own_frame): the
// map's footprint in the plane, the evidence of the robot's recent scans in its own odometry
// frame, and the global search between them (mapping/geometry/global_search.h).
//
// The map side (MapFootprint) is kept for the whole map, unlike the registrar's rolling local
// map: a 5 cm cell set of its vertical structure (the height band of every registered 3D scan
// above its base, the returns of every registered planar-laser scan) and of everything it has
// seen. Its GlobalGrid is rebuilt lazily, when a search needs it and the footprint grew.
//
// The robot side (HeldEvidence): the same projection of each held scan, in the session's odometry
// frame, kept over the last evidence_path_m of odometry only — odometry drifts (the simulator's
// default 1°/m bends a 5 m path by 5°), so older scans would distort the picture more than they
// add to it. A search runs when the robot has moved on since the last one (search_every_*), and
// its answer is taken only when unique (GlobalMatch::unique) and confirmed: two rooms alike are
// told apart once the robot sees what differs, not before.
//
// Confirmed: a unique answer is a candidate; the session is localised when a later search, after
// the robot moved confirm_after_m (or turned confirm_after_rad) on, finds a unique answer that
// places the robot where the candidate does (confirm_m, confirm_rad), from other scans (the
// evidence starts anew at each candidate). Uniqueness alone cannot
// refuse a look-alike of a place the map does not hold yet: on the lab, route 2's first stop
// stands in a room the first robot never entered, and its one scan matched the room 27 m away
// that the first robot did map — score 0.84, no runner-up, NDT inliers 0.97 there. Its next stop,
// outside that room, does not agree.
//
// No PCL. Not thread-safe (the registrar's worker thread).
#ifndef HYBRIDMAP_MAPPING_REGISTRATION_SESSION_LOCALISER_H_
#define HYBRIDMAP_MAPPING_REGISTRATION_SESSION_LOCALISER_H_

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/container/flat_hash_set.h"
#include "core/pose.h"
#include "mapping/geometry/global_search.h"

namespace hybridmap::mapping {

// The global search of a session: a runner-up outside the winner's basin at 0.85 × the winner
// is enough to wait. Stricter than that (0.75, before open floor counted against a placement and
// basins were told by connectivity), a robot that left one of two identical rooms never
// localised: in the corridor outside, the mirrored place still scored 0.81 × the true one (its
// dead end and far doorway are a few % of the points). Looser is not safe alone: the map's far
// parts are sparse (an LMS200 maps a wall 25 m away with a point per 45 cm), so the true place,
// seen from afar by the robots before, can score below a look-alike they mapped from close by
// (lab route 2's second stop: 0.51 at its true place, 0.82 at the room 23 m away that mirrors
// it) — which is why a unique answer is only a candidate until later scans confirm it.
// Bounded by kServerSearchMaxNodes: a truncated search is not unique, and the next one (more
// evidence, which prunes better) tries again.
inline GlobalSearchOptions SessionGlobalSearchOptions() {
  GlobalSearchOptions options;
  options.ambiguity_ratio = 0.85;
  options.max_nodes = kServerSearchMaxNodes;
  return options;
}

struct SessionLocaliserOptions {
  GlobalSearchOptions search = SessionGlobalSearchOptions();
  // Height band above the base whose 3D points are vertical structure (walls, furniture), as the
  // correlative search's (ScanRegistrarOptions::correlative_min/max_height_m).
  double band_min_m = 0.15;
  double band_max_m = 2.2;
  double evidence_path_m = 3.0;  // odometry path length of the held scans searched together
  size_t evidence_max_scans = 40;
  // A new search once the robot moved this far or turned this much since the last one (or this
  // many scans were held since).
  double search_every_m = 0.5;
  double search_every_rad = 0.3;
  int search_every_scans = 20;
  // A candidate is confirmed by a unique answer this far on (odometry path, or heading) that
  // places the robot within ε_rad = confirm_rad + confirm_rad_per_m × d in heading and
  // confirm_m + confirm_m_per_m × d + ε_rad × d in position of where the candidate does, d the
  // odometry path between them: the odometry drifts between the two (the simulator's default
  // 1°/m: 4° over the 4 m between two lab stops, which moves the robot 0.27 m sideways).
  double confirm_after_m = 1.0;
  double confirm_after_rad = 0.5;
  double confirm_m = 0.1;
  double confirm_m_per_m = 0.05;
  double confirm_rad = 0.02;
  double confirm_rad_per_m = 0.035;
  // ... and never looser than these: over a long path the tolerance above grows without bound
  // (22.8 m between two searches of a held SR4000 robot: 19.8 m), and a confirmation that loose
  // confirms nothing. A candidate too far back is replaced by the new answer, which a nearer
  // search confirms. (The simulator's drift over 15 m: 0.26 rad, 1.3 m sideways at the end.)
  double confirm_max_m = 1.5;
  double confirm_max_rad = 0.3;
  // Evidence too small to say anything: fewer structure cells than this.
  size_t min_evidence_cells = 60;
  // Rebuild the map's grid when the footprint grew by this share (or it has none).
  double rebuild_growth = 0.02;
  // A held session's scans are searched again from the first (HeldEvidence::ReplayStep) once the
  // map's footprint grew by this share since they were last: robots mapping at once reach the
  // place where a held robot was only after it left (and its stream may have ended), and its new
  // scans alone search only where it is now. The replay searches every replay_every_m of the
  // path, one search per step (the worker's thread does not stall on a whole replay).
  double replay_growth = 0.5;
  double replay_every_m = 1.5;
  size_t replay_max_scans = 4000;  // the held scans kept for it (the oldest are dropped)
  // σ of the pose a unique answer gives (x, y; yaw), the prior of the session's first
  // registrations: at least the search's own resolution.
  double localised_sigma_m = 0.08;
  double localised_sigma_rad = 0.03;
};

// The map's plane footprint at the search's resolution.
class MapFootprint {
 public:
  explicit MapFootprint(const SessionLocaliserOptions& options);
  void AddStructure(const std::vector<Eigen::Vector2f>& points);
  void AddSeen(const std::vector<Eigen::Vector2f>& points);
  bool empty() const { return structure_.empty(); }
  size_t structure_cells() const { return structure_.size(); }
  // The grid of the current footprint; rebuilt when it grew by rebuild_growth since the last
  // build. Null when empty.
  const GlobalGrid* Grid();

 private:
  SessionLocaliserOptions options_;
  absl::flat_hash_set<uint64_t> structure_;
  absl::flat_hash_set<uint64_t> seen_;
  std::unique_ptr<GlobalGrid> grid_;
  size_t built_at_cells_ = 0;
};

// What one localisation attempt found.
struct LocaliseAttempt {
  bool searched = false;   // a search ran (else: too little new evidence since the last one)
  bool candidate = false;  // a unique answer, not confirmed yet
  bool localised = false;  // a unique answer that confirmed the candidate: map_from_odom is set
  core::Pose map_from_odom;
  GlobalMatch match;
  size_t evidence_scans = 0;
  size_t evidence_cells = 0;
  std::string detail;  // for people: what the search found and why it was (not) taken
};

// The evidence of one session whose odometry frame is its own.
class HeldEvidence {
 public:
  explicit HeldEvidence(const SessionLocaliserOptions& options) : options_(options) {}
  // One held scan: its structure points projected to the plane in the odometry frame, taken at
  // `odometry` (odom ← base).
  void Add(const std::vector<Eigen::Vector2f>& odom_points, const core::Pose& odometry);
  // Searches `footprint` when the robot moved on enough since the last search.
  LocaliseAttempt TryLocalise(MapFootprint& footprint);
  size_t scans() const { return scans_.size(); }

  // What a replay found: `attempt` as TryLocalise's; when localised, map_from_odom holds at the
  // odometry of the held scan `held_index` (0: the first Add) that localised it.
  struct Replayed {
    LocaliseAttempt attempt;
    size_t held_index = 0;
    core::Pose odometry;
  };
  // One step of a replay: every held scan so far searched again from the first against
  // `footprint` as it is then (a search every replay_every_m, with the same confirmation), at
  // most one search per step. A replay starts when the footprint grew by replay_growth since the
  // last one started (or since this session's first search). Returns the replay's answer when it
  // localised the session or went through every held scan without, nullopt while none runs or it
  // is under way (replaying()).
  std::optional<Replayed> ReplayStep(MapFootprint& footprint);
  bool replaying() const { return replay_ != nullptr; }

 private:
  struct HeldScan {
    core::Pose odometry;
    double path_m = 0.0;  // odometry path length from the session's first held scan
    std::vector<Eigen::Vector2f> points;
  };
  SessionLocaliserOptions options_;
  std::deque<HeldScan> scans_;
  // Every held scan (at most replay_max_scans, the newest), one point per search cell, for Replay;
  // `history_dropped_`: how many older ones were dropped.
  std::deque<HeldScan> history_;
  size_t history_dropped_ = 0;
  size_t replayed_at_cells_ = 0;  // the footprint's structure cells at the last replay's start
  std::unique_ptr<HeldEvidence> replay_;  // the replay under way
  size_t replay_next_ = 0;                // its next held scan (absolute index, as held_index)
  LocaliseAttempt replay_last_;           // its last search
  std::optional<core::Pose> last_search_;
  std::string last_search_detail_;  // what it found (LocaliseAttempt::detail)
  int scans_since_search_ = 0;
  // The last unique answer (map ← odom), where it was found: odometry, path length, heading.
  struct Candidate {
    core::Pose map_from_odom;
    double path_m = 0.0;
    double yaw_rad = 0.0;
  };
  // A unique answer `map_base` (map ← base of the latest scan): confirms the candidate (localised),
  // or becomes the candidate. `figures` describe the search.
  void Confirm(const core::Pose& map_base, const std::string& figures, LocaliseAttempt* attempt);
  std::optional<Candidate> candidate_;
  double path_m_ = 0.0;                      // odometry path length of every held scan so far
  std::optional<core::Pose> last_odometry_;  // of the last held scan
};

// Why a search's answer is not unique, for people ("the search stopped at its work limit", ...).
std::string WhyNotUnique(const GlobalMatch& match, const GlobalSearchOptions& options);
// A search's figures, for people: best and runner-up (score, pose), basin, work done.
std::string GlobalMatchFigures(const GlobalMatch& match);

// The plane projection of the points (already in a frame whose z is up) that lie between
// base_z + band_min_m and base_z + band_max_m.
std::vector<Eigen::Vector2f> StructureBand(const std::vector<Eigen::Vector3f>& points,
                                           double base_z, const SessionLocaliserOptions& options);
// The plane projection of the points in the height band [z_min, z_max]: walls, furniture,
// pillars; not the floor or the ceiling (the correlative search's structure too).
std::vector<Eigen::Vector2f> HeightBand(const std::vector<Eigen::Vector3f>& points, float z_min,
                                        float z_max);

}  // namespace hybridmap::mapping

#endif  // HYBRIDMAP_MAPPING_REGISTRATION_SESSION_LOCALISER_H_
