#include "engine/map_worker.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <iterator>
#include <limits>
#include <map>
#include <numeric>
#include <set>
#include <thread>
#include <utility>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "core/draco_codec.h"
#include "mapping/geometry/free_space.h"
#include "mapping/geometry/tiles.h"
#include "mapping/registration/options.h"
#include "mapping/registration/scan_registrar.h"

namespace hybridmap::engine {
namespace {

constexpr int kSensorKindTofCamera = 2;    // hybridmap.v1.SENSOR_KIND_TOF_CAMERA
constexpr int kSensorKindPlanarLaser = 5;  // hybridmap.v1.SENSOR_KIND_LIDAR_2D_PLANAR
// Stored laser scans are read back in chunks of this many when the laser map is rebuilt.
constexpr size_t kLaserSeedChunkScans = 256;
// A refused scan is retried at most this many times, each time after a scan registered within
// the submap radius of its guess since its last attempt; then it stays unregistered.
constexpr int kMaxRetryAttempts = 8;
// Refused scans remembered for retries (the oldest are given up beyond this).
constexpr size_t kMaxRetryScans = 4096;
// After a failed commit (or a failed read of what to register) the worker waits this long before
// it reloads the map from the store and tries again, doubling the wait up to the maximum while
// the store keeps failing (a full disk, a locked or broken database).
constexpr std::chrono::milliseconds kStoreRetryInitialWait{100};
constexpr std::chrono::milliseconds kStoreRetryMaxWait{5000};

// Limits for decoding stored scans (already checked against the per-scan cap at intake).
core::DracoDecodeLimits StoredScanDecodeLimits() {
  core::DracoDecodeLimits limits;
  limits.max_points = 50'000'000;
  limits.max_bytes = size_t{1} << 30;
  return limits;
}

// The reasons of a refusal that may change when the map grows (not too few points; an
// undecodable payload has no reason of the registrar's).
using Reason = mapping::UnregisteredReason;
constexpr Reason kRetryableReasons[] = {Reason::kEmptySubmap, Reason::kNotConverged,
                                        Reason::kPoorFitness, Reason::kCorrectionTooLarge,
                                        Reason::kAmbiguous,   Reason::kFreeSpaceConflict};

bool Retryable(Reason reason) {
  return std::find(std::begin(kRetryableReasons), std::end(kRetryableReasons), reason) !=
         std::end(kRetryableReasons);
}

// The same for a stored reason ("name: detail", as ProcessBatch writes it).
bool RetryableReason(const std::string& reason) {
  return std::any_of(std::begin(kRetryableReasons), std::end(kRetryableReasons), [&](Reason r) {
    return absl::StartsWith(reason, absl::StrCat(mapping::UnregisteredReasonName(r), ":"));
  });
}

double MillisSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start)
      .count();
}

// Encodes a tile's points as Draco parts of about kTargetTilePartBytes or less, in one pass: a
// denser tile is cut by point count into slabs along its longest axis, each an independent point
// cloud. kTilePartPoints × the measured ~3.3 bytes per point (LOD 0, 16 bits) ≈ 210 KiB; even at
// 16 bits uncompressed (6 bytes per point) a part stays far below kMaxTilePartBytes.
constexpr size_t kTilePartPoints = 65'536;

absl::StatusOr<std::vector<storage::TilePart>> EncodeTileParts(const core::PointCloud& cloud) {
  core::DracoEncodeOptions options;
  options.quantization_bits = kTileQuantizationBits;
  auto encode = [&](const core::PointCloud& points) -> absl::StatusOr<storage::TilePart> {
    auto e = core::EncodeDraco(points, options);
    if (!e.ok()) return e.status();
    if (e->bytes.size() > storage::kMaxTilePartBytes) {
      return absl::InternalError(
          absl::StrCat("tile part of ", e->bytes.size(), " bytes exceeds the part cap"));
    }
    storage::TilePart part;
    part.codec = e->codec;
    part.codec_version = e->codec_version;
    part.point_count = e->point_count;
    part.payload = std::move(e->bytes);
    return part;
  };
  std::vector<storage::TilePart> parts;
  if (cloud.size() <= kTilePartPoints) {
    auto part = encode(cloud);
    if (!part.ok()) return part.status();
    parts.push_back(std::move(*part));
    return parts;
  }
  const core::Bounds b = core::ComputeBounds(cloud);
  int axis = 0;
  (b.max - b.min).maxCoeff(&axis);
  std::vector<uint32_t> order(cloud.size());
  std::iota(order.begin(), order.end(), 0u);
  std::sort(order.begin(), order.end(),
            [&](uint32_t a, uint32_t c) { return cloud.points[a][axis] < cloud.points[c][axis]; });
  const size_t n_parts = (cloud.size() + kTilePartPoints - 1) / kTilePartPoints;
  const size_t per_part = (cloud.size() + n_parts - 1) / n_parts;  // balanced slabs
  for (size_t begin = 0; begin < cloud.size(); begin += per_part) {
    core::PointCloud slab;
    const size_t end = std::min(cloud.size(), begin + per_part);
    slab.points.reserve(end - begin);
    for (size_t i = begin; i < end; ++i) slab.points.push_back(cloud.points[order[i]]);
    auto part = encode(slab);
    if (!part.ok()) return part.status();
    parts.push_back(std::move(*part));
  }
  return parts;
}

absl::StatusOr<core::PointCloud> DecodeTile(const storage::TileData& tile) {
  core::PointCloud cloud;
  core::DracoDecodeLimits limits;
  limits.max_points = 50'000'000;
  for (const storage::TilePart& part : tile.parts) {
    auto decoded = core::DecodeDraco(part.payload, limits);
    if (!decoded.ok()) {
      return absl::DataLossError(
          absl::StrCat("tile ", tile.key.ToString(), ": ", decoded.status().message()));
    }
    cloud.points.insert(cloud.points.end(), decoded->points.begin(), decoded->points.end());
  }
  return cloud;
}

// Jobs' on_done, by scan id, to answer without registering them.
using Waiting = std::vector<std::pair<int64_t, std::function<void(const RegistrationOutcome&)>>>;

// Calls each on_done (those set) with `why`.
void AnswerAll(Waiting& waiting, const absl::Status& why) {
  for (auto& [id, done] : waiting) {
    if (!done) continue;
    RegistrationOutcome outcome;
    outcome.scan_id = id;
    outcome.status = why;
    done(outcome);
  }
}

}  // namespace

// One map's worker. Everything below `mu_` is touched only by the worker thread.
class MapWorker {
 public:
  MapWorker(std::string map_name, MapWorkerOptions options,
            std::unique_ptr<storage::MapStore> store, storage::MapSettings settings)
      : map_name_(std::move(map_name)),
        options_(std::move(options)),
        store_(std::move(store)),
        settings_(std::move(settings)) {}

  ~MapWorker() { Stop(); }

  absl::Status Start() {
    auto pending = store_->ListScansWithoutRegistration(map_name_);
    if (!pending.ok()) return pending.status();
    {
      std::lock_guard<std::mutex> lock(mu_);
      for (int64_t id : *pending) recovering_[id] = nullptr;
    }
    recovery_batch_scans_ = 1;
    if (!pending->empty()) {
      spdlog::info("map {}: {} stored scans await registration; recovering them first", map_name_,
                   pending->size());
    }
    thread_ = std::thread([this] { Run(); });
    return absl::OkStatus();
  }

  absl::Status Enqueue(RegistrationJob job) {
    std::unique_lock<std::mutex> lock(mu_);
    if (auto it = recovering_.find(job.scan_id); it != recovering_.end()) {
      it->second = std::move(job.on_done);  // the recovery pass registers it
      return absl::OkStatus();
    }
    // Already taken by the recovery pass (the first scan of a map is stored, then enqueued, and
    // the worker created by that enqueue finds it pending): registering it again would commit
    // it twice. Its outcome reaches this caller when the recovery batch is done.
    if (auto it = recovery_in_flight_.find(job.scan_id); it != recovery_in_flight_.end()) {
      if (job.on_done) it->second.push_back(std::move(job.on_done));
      return absl::OkStatus();
    }
    space_.wait(lock, [&] { return stopping_ || queue_.size() < options_.queue_scans; });
    if (!abandoned_.ok()) return abandoned_;
    if (stopping_) return absl::UnavailableError("server is shutting down");
    queue_.push_back(std::move(job));
    work_.notify_one();
    return absl::OkStatus();
  }

  // Stop(), then the scans still queued or awaiting recovery are not registered: each on_done
  // gets `why`, and so does every later Enqueue (the map is being deleted).
  void Abandon(const absl::Status& why) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      abandoned_ = why;
    }
    Stop();
    std::deque<RegistrationJob> queued;
    Waiting waiting;
    {
      std::lock_guard<std::mutex> lock(mu_);
      queued.swap(queue_);
      for (auto& [id, done] : recovering_) waiting.emplace_back(id, std::move(done));
      for (auto& [id, dones] : recovery_in_flight_) {
        for (auto& done : dones) waiting.emplace_back(id, std::move(done));
      }
      recovering_.clear();
      recovery_in_flight_.clear();
    }
    for (RegistrationJob& job : queued) waiting.emplace_back(job.scan_id, std::move(job.on_done));
    AnswerAll(waiting, why);
  }

  void Stop() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (stopping_ && !thread_.joinable()) return;
      stopping_ = true;
    }
    work_.notify_all();
    space_.notify_all();
    if (thread_.joinable()) thread_.join();
  }

 private:
  void Run() {
    while (true) {
      if (out_of_sync_) {
        if (!Resync()) break;        // stopping
        if (out_of_sync_) continue;  // the store failed again: wait longer
      }
      std::vector<RegistrationJob> batch;
      if (!TakeRecoveryBatch(&batch)) {
        // Idle with held scans to register or a replay of held sessions under way: a step of it,
        // then look again.
        if (!releases_.empty() && QueueEmpty()) {
          ReleaseStep();
          continue;
        }
        if (registrar_ && registrar_->relocalising() && QueueEmpty()) {
          RelocaliseHeld();
          continue;
        }
        std::unique_lock<std::mutex> lock(mu_);
        work_.wait(lock, [&] { return stopping_ || !queue_.empty(); });
        if (stopping_) break;
        while (!queue_.empty() && batch.size() < options_.max_batch_scans) {
          batch.push_back(std::move(queue_.front()));
          queue_.pop_front();
        }
        space_.notify_all();
      }
      if (batch.empty()) continue;
      ProcessBatch(batch);
      ReleaseStep();  // held scans of localised sessions, a batch after each batch of new ones
      std::lock_guard<std::mutex> lock(mu_);
      if (stopping_) break;
    }
    std::lock_guard<std::mutex> lock(mu_);
    if (!queue_.empty() || !recovering_.empty()) {
      spdlog::info("map {}: stopping with {} scans pending; they are registered at next start",
                   map_name_, queue_.size() + recovering_.size());
    }
  }

  // After a failed commit: what the worker holds in memory (the registrar's local map and
  // sessions, the decoded tiles, free-space evidence, held, refused and released scans) may say
  // more than the store does, so it is dropped; Resync reloads it from the store, as at a start.
  // The queued scans wait for Resync too; their on_done (and those of recovered scans a stream
  // re-sent) get `why` now, so no stream waits for the store to come back.
  void RollBack(const absl::Status& why) {
    registrar_.reset();
    tiles_.clear();
    free_space_.reset();
    refused_.clear();
    held_.clear();
    releases_.clear();
    out_of_sync_ = true;
    Waiting waiting;
    {
      std::lock_guard<std::mutex> lock(mu_);
      for (RegistrationJob& job : queue_) recovering_[job.scan_id] = std::move(job.on_done);
      queue_.clear();
      for (auto& [id, done] : recovering_) {
        if (done) waiting.emplace_back(id, std::move(done));
        done = nullptr;
      }
      space_.notify_all();
    }
    AnswerAll(waiting, why);
  }

  // Waits (kStoreRetryInitialWait, doubling while the store keeps failing), then takes every
  // scan the store holds without a result — the failed batch's, the queued ones (with their
  // on_done), those held — for a recovery pass; the next batch reloads the registrar from the
  // store (EnsureRegistrar). False when stopping.
  bool Resync() {
    {
      std::unique_lock<std::mutex> lock(mu_);
      if (work_.wait_for(lock, store_retry_wait_, [&] { return stopping_; })) return false;
    }
    store_retry_wait_ = std::min(store_retry_wait_ * 2, kStoreRetryMaxWait);
    auto pending = store_->ListScansWithoutRegistration(map_name_);
    if (!pending.ok()) {
      spdlog::error("map {}: cannot list the scans to register again: {}", map_name_,
                    std::string(pending.status().message()));
      return true;  // out of sync still: waits longer
    }
    std::lock_guard<std::mutex> lock(mu_);
    for (RegistrationJob& job : queue_) recovering_[job.scan_id] = std::move(job.on_done);
    queue_.clear();
    for (int64_t id : *pending) recovering_.try_emplace(id);
    space_.notify_all();
    recovery_batch_scans_ = 1;
    out_of_sync_ = false;
    spdlog::info("map {}: registering {} scans again after a store failure", map_name_,
                 recovering_.size());
    return true;
  }

  bool QueueEmpty() {
    std::lock_guard<std::mutex> lock(mu_);
    return queue_.empty() && !stopping_;
  }

  // A stored scan as a job of this map (an empty cloud when its payload does not decode).
  RegistrationJob JobOf(const storage::ScanRecord& s) const {
    RegistrationJob job;
    job.scan_id = s.id;
    job.map_name = map_name_;
    job.session = s.session_name;
    job.robot = s.robot_name;
    job.seq = s.seq;
    job.stamp_ns = s.stamp_ns;
    job.sensor_kind = s.sensor_kind;
    job.odom_pose = s.odom_pose;
    job.extrinsic = s.extrinsic;
    job.own_odom_frame = s.own_odom_frame;
    auto cloud = core::DecodeDraco(s.payload, StoredScanDecodeLimits());
    if (cloud.ok()) job.cloud = std::move(*cloud);
    return job;
  }

  // Loads the next scans of the start-up recovery from the database. False when none is left.
  bool TakeRecoveryBatch(std::vector<RegistrationJob>* batch) {
    std::vector<int64_t> ids;
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (stopping_) return false;
      for (const auto& [id, done] : recovering_) {
        ids.push_back(id);
        if (ids.size() >= std::min(recovery_batch_scans_, options_.max_batch_scans)) break;
      }
    }
    if (ids.empty()) return false;
    // Progress early and often: the first recovery batch is one scan, each next one twice the
    // last up to max_batch_scans, so a restart commits after its first registration and a server
    // restarted over and over still gets through its backlog.
    recovery_batch_scans_ = std::min(recovery_batch_scans_ * 2, options_.max_batch_scans);
    auto scans = store_->ListScansById(map_name_, ids);
    if (!scans.ok()) {  // they stay recovering: tried again after a wait
      spdlog::error("map {}: cannot load pending scans: {}", map_name_,
                    std::string(scans.status().message()));
      RollBack(scans.status());
      return true;
    }
    for (const storage::ScanRecord& s : *scans) batch->push_back(JobOf(s));
    std::lock_guard<std::mutex> lock(mu_);
    for (RegistrationJob& job : *batch) {
      auto it = recovering_.find(job.scan_id);
      if (it != recovering_.end()) {
        job.on_done = std::move(it->second);
        recovering_.erase(it);
      }
      recovery_in_flight_[job.scan_id];
    }
    for (int64_t id : ids) recovering_.erase(id);  // ids that no longer exist
    return true;
  }

  // The registrar's sensor profiles: the map's main sensor's options first — the kind of its
  // first stored scan that is not a planar-laser scan (a planar laser is the pose source beside a
  // 3D sensor and says nothing about how the 3D scans move); a ToF camera gets Sr4000Options,
  // every other kind Lms200Options — then the other of the two, for robots with the other kind
  // in the same map (ProfileOf). When only planar-laser scans are stored so far, the ToF camera's:
  // a robot with a pose laser moves continuously, which those defaults are made for. The map-wide
  // parts (local map, laser map, footprint) follow the main profile (ScanRegistrar::Create).
  // Every scan is stored before it is queued, so the first batch's scans are among those read.
  static int MainSensorKind(const std::vector<storage::ScanRecord>& scans) {
    for (const storage::ScanRecord& scan : scans) {
      if (scan.sensor_kind != kSensorKindPlanarLaser) return scan.sensor_kind;
    }
    return kSensorKindTofCamera;
  }
  static bool TofProfile(int sensor_kind) {
    return sensor_kind == kSensorKindTofCamera || sensor_kind == kSensorKindPlanarLaser;
  }
  // The profile of a scan of `sensor_kind`: 0 when it is the main profile's kind, else 1. A planar
  // laser's scans go with the ToF camera (the pose laser beside it).
  int ProfileOf(int sensor_kind) const { return TofProfile(sensor_kind) == tof_main_ ? 0 : 1; }

  absl::Status EnsureRegistrar() {
    if (registrar_) return absl::OkStatus();
    // The map's stored scans (without payloads), for the options and the laser map's rebuild.
    auto scans = store_->ListScans(map_name_, "", /*with_payload=*/false);
    if (!scans.ok()) return scans.status();
    tof_main_ = TofProfile(MainSensorKind(*scans));
    auto method = mapping::ParseRegistrationMethod(settings_.registration_method);
    if (!method.ok()) return method.status();
    std::vector<mapping::ScanRegistrarOptions> profiles = {mapping::Sr4000Options(),
                                                           mapping::Lms200Options()};
    if (!tof_main_) std::swap(profiles[0], profiles[1]);
    for (mapping::ScanRegistrarOptions& options : profiles) {
      options.method = *method;
      options.preprocess.voxel_leaf_m = settings_.voxel_leaf_m;
    }
    auto registrar = mapping::ScanRegistrar::Create(profiles[0], {profiles[1]});
    if (!registrar.ok()) return registrar.status();
    registrar_ = std::move(*registrar);
    tile_options_.tile_edge_m = settings_.tile_edge_m;
    tile_options_.leaf_m = settings_.voxel_leaf_m;
    if (options_.clear_free_space) {
      auto free_space = mapping::FreeSpaceMap::Create(mapping::FreeSpaceOptions{});
      if (!free_space.ok()) return free_space.status();
      free_space_ = std::move(*free_space);
    }
    return LoadMapState(*scans);
  }

  // After a restart: the current tiles into the cache, LOD 0 into the registrar's local map.
  absl::Status LoadMapState(const std::vector<storage::ScanRecord>& scans) {
    core::PointCloud lod0;
    for (int lod = 0; lod < tile_options_.lod_count; ++lod) {
      auto version = store_->ForEachCurrentTile(
          map_name_, core::Layer::kPoints, lod, [&](const storage::TileData& tile) -> absl::Status {
            auto cloud = DecodeTile(tile);
            if (!cloud.ok()) return cloud.status();
            if (lod == 0) {
              lod0.points.insert(lod0.points.end(), cloud->points.begin(), cloud->points.end());
            }
            tiles_[tile.key] = std::move(*cloud);
            return absl::OkStatus();
          });
      if (!version.ok()) return version.status();
    }
    auto registrations = store_->GetRegistrations(map_name_, "", storage::kLatestVersion);
    if (!registrations.ok()) return registrations.status();
    auto laser_scans = SeedLaserMap(*registrations, scans);
    if (!laser_scans.ok()) return laser_scans.status();
    if (lod0.empty() && *laser_scans == 0) return absl::OkStatus();
    const storage::RegistrationRecord* last = nullptr;
    for (const auto& r : *registrations) {
      if (r.status == storage::RegistrationStatus::kRegistered &&
          (last == nullptr || r.scan_id > last->scan_id)) {
        last = &r;
      }
    }
    core::Pose last_pose, last_odom;
    if (last != nullptr) {
      last_pose = last->corrected;
      last_odom = last->guess;
      if (auto scan = store_->ListScansById(map_name_, {last->scan_id});
          scan.ok() && !scan->empty()) {
        last_odom = scan->front().odom_pose;
      }
    }
    registrar_->SeedMap(lod0, last_pose, last_odom);
    // Every session re-anchors on its own registered scans, in upload order; refused scans wait
    // for the map around them to grow, as before the restart.
    std::map<int64_t, const storage::ScanRecord*> by_id;
    for (const storage::ScanRecord& scan : scans) by_id[scan.id] = &scan;
    std::vector<const storage::RegistrationRecord*> ordered;
    for (const auto& r : *registrations) ordered.push_back(&r);
    std::sort(ordered.begin(), ordered.end(),
              [](const auto* a, const auto* b) { return a->scan_id < b->scan_id; });
    for (const storage::RegistrationRecord* r : ordered) {
      auto scan = by_id.find(r->scan_id);
      if (scan == by_id.end()) continue;
      if (r->status == storage::RegistrationStatus::kRegistered) {
        registrar_->SeedSession(
            RegistrarSession(r->robot_name, r->session_name, scan->second->own_odom_frame),
            r->corrected, scan->second->odom_pose);
      } else if (r->status == storage::RegistrationStatus::kUnregistered &&
                 RetryableReason(r->reason)) {
        RefusedScan& refused = refused_[r->scan_id];
        refused.guess = r->guess.translation;
        refused.profile = ProfileOf(scan->second->sensor_kind);
      }
    }
    spdlog::info("map {}: continued from {} tiles ({} LOD 0 points), laser map of {} scans",
                 map_name_, tiles_.size(), lod0.size(), *laser_scans);
    return absl::OkStatus();
  }

  // After a restart: the 2D laser map rebuilt from the registered planar-laser scans at their
  // corrected poses, in upload (scan id) order as the registrar first built it, so the next laser
  // scan is matched against the same map instead of starting a new one. Returns their count.
  absl::StatusOr<size_t> SeedLaserMap(const std::vector<storage::RegistrationRecord>& results,
                                      const std::vector<storage::ScanRecord>& scans) {
    std::map<int64_t, core::Pose> corrected;  // registered scans, by id
    for (const storage::RegistrationRecord& r : results) {
      if (r.status == storage::RegistrationStatus::kRegistered) corrected[r.scan_id] = r.corrected;
    }
    std::vector<int64_t> ids;
    for (const storage::ScanRecord& scan : scans) {
      if (scan.sensor_kind == kSensorKindPlanarLaser && corrected.count(scan.id) > 0) {
        ids.push_back(scan.id);
      }
    }
    std::sort(ids.begin(), ids.end());
    const core::DracoDecodeLimits limits = StoredScanDecodeLimits();
    size_t seeded = 0;
    for (size_t begin = 0; begin < ids.size(); begin += kLaserSeedChunkScans) {
      const std::vector<int64_t> chunk(
          ids.begin() + begin, ids.begin() + std::min(ids.size(), begin + kLaserSeedChunkScans));
      auto records = store_->ListScansById(map_name_, chunk);
      if (!records.ok()) return records.status();
      for (const storage::ScanRecord& record : *records) {
        auto cloud = core::DecodeDraco(record.payload, limits);
        if (!cloud.ok()) continue;  // it was not registered from this payload either
        registrar_->SeedLaserScan(*cloud, corrected.at(record.id), record.extrinsic);
        ++seeded;
      }
    }
    return seeded;
  }

  // The registrar's session of a scan: the robot's (its odometry is one frame across its
  // sessions), or, when the session's odometry frame is its own, the session's.
  static std::string RegistrarSession(const std::string& robot, const std::string& session,
                                      bool own_odom_frame) {
    if (own_odom_frame) return absl::StrCat("session:", session);
    return robot.empty() ? session : robot;
  }

  // Calls every job's on_done (and those of streams that re-sent a recovered scan meanwhile).
  void Deliver(const std::vector<RegistrationJob>& batch,
               std::vector<RegistrationOutcome>& outcomes, core::Version version,
               const absl::Status& status) {
    for (size_t i = 0; i < batch.size(); ++i) {
      outcomes[i].version = outcomes[i].held ? 0 : version;
      outcomes[i].status = status;
      if (batch[i].on_done) batch[i].on_done(outcomes[i]);
      std::vector<std::function<void(const RegistrationOutcome&)>> late;
      {
        std::lock_guard<std::mutex> lock(mu_);
        if (auto it = recovery_in_flight_.find(batch[i].scan_id); it != recovery_in_flight_.end()) {
          late = std::move(it->second);
          recovery_in_flight_.erase(it);
        }
      }
      for (const auto& done : late) done(outcomes[i]);
    }
  }

  void ProcessBatch(std::vector<RegistrationJob>& batch) {
    const auto start = std::chrono::steady_clock::now();
    std::vector<RegistrationOutcome> outcomes(batch.size());
    std::vector<storage::ScanRegistration> registrations;
    mapping::TileClouds added;  // per key, over the whole batch
    size_t n_registered = 0;
    size_t n_laser = 0;
    size_t n_retried = 0;
    size_t n_released = 0;
    std::set<std::string> localised;             // registrar sessions localised in this batch
    std::vector<Eigen::Vector3d> registered_at;  // map-frame positions of the scans registered
    absl::Status batch_status = EnsureRegistrar();
    for (size_t i = 0; i < batch.size() && batch_status.ok(); ++i) {
      RegistrationJob& job = batch[i];
      RegistrationOutcome& out = outcomes[i];
      out.scan_id = job.scan_id;
      out.session = job.session;
      out.seq = job.seq;
      storage::ScanRegistration reg;
      reg.scan_id = job.scan_id;
      reg.guess = job.odom_pose;
      reg.corrected = job.odom_pose;
      if (job.cloud.empty()) {
        reg.status = storage::RegistrationStatus::kUnregistered;
        reg.reason = "payload could not be decoded";
      } else {
        // A planar laser's scan registers in the plane and anchors the next scans' guesses; its
        // map_points are empty, so it adds no tile points (the batch's version still records
        // its result, as for an unregistered scan).
        const bool laser = job.sensor_kind == kSensorKindPlanarLaser;
        n_laser += laser ? 1 : 0;
        const std::string session = RegistrarSession(job.robot, job.session, job.own_odom_frame);
        const mapping::ScanContext context{session, job.retry, job.own_odom_frame,
                                           ProfileOf(job.sensor_kind), job.stamp_ns};
        absl::StatusOr<mapping::ScanResult> r =
            laser ? registrar_->AddPlanarLaserScan(job.cloud, job.odom_pose, job.extrinsic, context)
                  : registrar_->AddScan(job.cloud, job.odom_pose, job.extrinsic, context);
        if (!r.ok()) {
          reg.status = storage::RegistrationStatus::kUnregistered;
          reg.reason = std::string(r.status().message());
        } else {
          spdlog::debug("map {}: scan {} (session {}, seq {}){}: {} — {}", map_name_, job.scan_id,
                        job.session, job.seq, job.retry ? " retried" : "",
                        r->status == mapping::ScanStatus::kRegistered
                            ? "registered"
                            : mapping::UnregisteredReasonName(r->reason),
                        r->detail);
          if (r->localised && held_.count(session) > 0) localised.insert(session);
          reg.guess = r->guess;
          reg.corrected = r->pose;
          reg.fitness = r->fitness_rmse_m;
          reg.iterations = r->iterations;
          out.inlier_ratio = r->inlier_ratio;
          out.converged = r->converged;
          out.correction_m = r->correction_m;
          out.correction_rad = r->correction_rad;
          if (r->status == mapping::ScanStatus::kRegistered) {
            reg.status = storage::RegistrationStatus::kRegistered;
            reg.reason = r->detail;  // how it was placed: the matcher's figures, for people
            ++n_registered;
            registered_at.push_back(r->pose.translation);
            if (job.released) {
              ++n_released;
            } else if (job.retry) {
              ++n_retried;
              refused_.erase(job.scan_id);
            }
            r->map_points.intensity.clear();
            if (free_space_) {
              free_space_->AddScan(r->map_points, (r->pose * job.extrinsic).translation);
            }
            for (auto& [key, cloud] : mapping::BinIntoTilesAllLods(r->map_points, tile_options_)) {
              core::PointCloud& acc = added[key];
              acc.points.insert(acc.points.end(), cloud.points.begin(), cloud.points.end());
            }
          } else if (r->status == mapping::ScanStatus::kHeld) {
            // Nothing is written: the scan stays pending (a restart holds it again).
            reg.status = storage::RegistrationStatus::kPending;
            out.held = true;
            reg.reason = r->detail;
            held_[session].push_back(job.scan_id);
          } else {
            reg.status = storage::RegistrationStatus::kUnregistered;
            reg.reason = absl::StrCat(mapping::UnregisteredReasonName(r->reason), ": ", r->detail);
            if (Retryable(r->reason)) RememberRefused(job, r->guess.translation);
          }
        }
      }
      out.registered = reg.status == storage::RegistrationStatus::kRegistered;
      out.reason = reg.reason;
      out.pose = reg.corrected;
      out.fitness_rmse_m = reg.fitness;
      out.iterations = reg.iterations;
      // A retry refused again keeps its stored result (nothing to write); a held scan has none.
      if (!out.held && (!job.retry || job.released || out.registered)) {
        registrations.push_back(std::move(reg));
      }
    }
    if (batch_status.ok() && registrations.empty() && added.empty()) {  // retries, held scans
      Deliver(batch, outcomes, 0, batch_status);
      return;
    }

    const double register_ms = MillisSince(start);
    const auto tiles_start = std::chrono::steady_clock::now();
    storage::VersionCommit commit;
    std::map<core::TileKey, core::PointCloud> merged;
    if (batch_status.ok()) {
      for (auto& [key, points] : added) {
        auto it = tiles_.find(key);
        merged[key] = mapping::MergeTile(it == tiles_.end() ? core::PointCloud{} : it->second,
                                         points, tile_options_, key.lod);
      }
      RemoveSeenThrough(&merged);
      for (auto& [key, m] : merged) {
        if (m.empty()) {  // all of it seen through
          if (tiles_.count(key) > 0) commit.remove_tiles.push_back(key);
          continue;
        }
        auto parts = EncodeTileParts(m);
        if (!parts.ok()) {
          batch_status = parts.status();
          break;
        }
        commit.put_tiles.push_back({key, std::move(*parts)});
      }
    }
    const double tiles_ms = MillisSince(tiles_start);
    const auto commit_start = std::chrono::steady_clock::now();
    core::Version version = 0;
    if (batch_status.ok()) {
      commit.map_name = map_name_;
      commit.scan_id = batch.back().scan_id;
      commit.cause = batch.size() == 1
                         ? absl::StrCat("scan ", batch.front().scan_id,
                                        n_registered == 1 ? " registered" : " unregistered")
                         : absl::StrCat("scans ", batch.front().scan_id, "..", batch.back().scan_id,
                                        ": ", n_registered, " registered, ",
                                        batch.size() - n_registered, " unregistered");
      if (n_laser > 0) absl::StrAppend(&commit.cause, " (", n_laser, " planar laser)");
      if (n_retried > 0) {
        absl::StrAppend(&commit.cause, " (", n_retried, " refused earlier, merged on retry)");
      }
      if (n_released > 0) {
        absl::StrAppend(&commit.cause, " (", n_released,
                        " held until their session was localised)");
      }
      commit.registrations = std::move(registrations);
      auto committed = store_->CommitVersion(commit);
      if (committed.ok()) {
        version = *committed;
        for (auto& [key, cloud] : merged) {
          if (cloud.empty()) {
            tiles_.erase(key);
          } else {
            tiles_[key] = std::move(cloud);
          }
        }
        if (options_.on_commit) options_.on_commit(map_name_, version);
      } else {
        batch_status = committed.status();
      }
    }
    if (!batch_status.ok()) {
      spdlog::error("map {}: batch of {} scans not committed: {} (registered again in {} ms)",
                    map_name_, batch.size(), std::string(batch_status.message()),
                    store_retry_wait_.count());
      RollBack(batch_status);
    } else {
      store_retry_wait_ = kStoreRetryInitialWait;
      spdlog::debug(
          "map {}: version {} ({}), {} tiles; register {:.0f} ms, tiles {:.0f} ms, "
          "commit {:.0f} ms; trail points removed so far {}",
          map_name_, version, commit.cause, commit.put_tiles.size(), register_ms, tiles_ms,
          MillisSince(commit_start), trail_points_removed_);
    }
    Deliver(batch, outcomes, version, batch_status);
    // Sessions localised now: their held scans are registered, newest first.
    if (batch_status.ok()) {
      for (const std::string& session : localised) ReleaseHeld(session);
      RelocaliseHeld();
    }
    // The map grew: scans refused earlier near what was just added are tried again.
    if (batch_status.ok() && !registered_at.empty()) RetryRefused(registered_at);
  }

  // Moving things' trails (mapping/geometry/free_space.h): the LOD 0 tiles holding voxels that
  // this batch's scans saw through (or new points in voxels seen through before) lose their
  // points in those voxels, and their coarser LODs are rebuilt from what is left. `merged` gets
  // every tile that changes (empty: the tile is removed).
  void RemoveSeenThrough(std::map<core::TileKey, core::PointCloud>* merged) {
    if (!free_space_) return;
    std::set<core::TileKey> lod0;
    for (const mapping::FreeSpaceMap::Box& box : free_space_->TakeChangedFree()) {
      for (const Eigen::Vector3d& corner : {box.min, box.max}) {
        lod0.insert(core::TileOf(corner, tile_options_.tile_edge_m, tile_options_.layer, 0));
      }
    }
    for (const core::TileKey& key : lod0) {
      auto in_batch = merged->find(key);
      auto stored = tiles_.find(key);
      if (in_batch == merged->end() && stored == tiles_.end()) continue;
      size_t removed = 0;
      core::PointCloud kept = free_space_->RemoveFree(
          in_batch != merged->end() ? in_batch->second : stored->second, &removed);
      if (removed == 0) continue;
      mapping::TileClouds lods = mapping::BinIntoTilesAllLods(kept, tile_options_);
      for (int lod = 1; lod < tile_options_.lod_count; ++lod) {
        core::TileKey coarse = key;
        coarse.lod = lod;
        auto it = lods.find(coarse);
        (*merged)[coarse] = it == lods.end() ? core::PointCloud{} : std::move(it->second);
      }
      (*merged)[key] = std::move(kept);
      trail_points_removed_ += removed;
    }
    for (auto it = merged->begin(); it != merged->end();) {  // empty and never stored: nothing
      it = it->second.empty() && tiles_.count(it->first) == 0 ? merged->erase(it) : std::next(it);
    }
  }

  // The scans held for `session` until it was localised, each as a retry, outward from where it
  // was localised so that each is re-anchored on the session's registered scan nearest in
  // odometry rather than on odometry that drifted over the whole held stretch: the held scan
  // `from` (index in held_[session]) and the later ones in upload order, then the earlier ones
  // newest first. By default (`from` past the last: the scan that localised the session is
  // registered already, and newer than all of them) newest first. Their results are written
  // whatever they are. Queued: ReleaseStep registers them a batch at a time, between the batches
  // of new scans (hundreds of held scans registered at once would stall every upload for minutes:
  // the queue fills and nothing is acknowledged).
  void ReleaseHeld(const std::string& session, size_t from = std::numeric_limits<size_t>::max()) {
    auto it = held_.find(session);
    if (it == held_.end()) return;
    const std::vector<int64_t> held = std::move(it->second);
    held_.erase(it);
    const auto start = static_cast<std::ptrdiff_t>(std::min(from, held.size()));
    spdlog::info("map {}: session {} localised; registering its {} held scans", map_name_, session,
                 held.size());
    releases_.push_back({session, {held.begin() + start, held.end()}, /*newest_first=*/false});
    releases_.push_back(
        {session,
         {held.rbegin() + (static_cast<std::ptrdiff_t>(held.size()) - start), held.rend()},
         /*newest_first=*/true});
  }

  // One batch of the queued releases (ReleaseHeld), sorted by time stamp (newest or oldest first)
  // and, of one stamp, in upload order (a frame's planar-laser scan before its 3D scan, which it
  // then places). A store failure drops the rest of that release (registered at the next start).
  void ReleaseStep() {
    while (!releases_.empty() && releases_.front().ids.empty()) releases_.pop_front();
    if (releases_.empty()) return;
    Release& release = releases_.front();
    const size_t n = std::min(release.ids.size(), options_.max_batch_scans);
    const std::vector<int64_t> chunk(release.ids.begin(),
                                     release.ids.begin() + static_cast<std::ptrdiff_t>(n));
    release.ids.erase(release.ids.begin(), release.ids.begin() + static_cast<std::ptrdiff_t>(n));
    auto scans = store_->ListScansById(map_name_, chunk);
    if (!scans.ok()) {  // they are pending in the store: Resync takes them
      spdlog::warn("map {}: cannot load held scans of session {}: {}", map_name_, release.session,
                   std::string(scans.status().message()));
      RollBack(scans.status());
      return;
    }
    const bool newest_first = release.newest_first;
    std::sort(scans->begin(), scans->end(),
              [newest_first](const storage::ScanRecord& a, const storage::ScanRecord& b) {
                if (a.stamp_ns != b.stamp_ns) {
                  return newest_first ? a.stamp_ns > b.stamp_ns : a.stamp_ns < b.stamp_ns;
                }
                return a.id < b.id;
              });
    std::vector<RegistrationJob> batch;
    for (const storage::ScanRecord& s : *scans) {
      RegistrationJob job = JobOf(s);
      job.retry = true;
      job.released = true;
      batch.push_back(std::move(job));
    }
    if (!batch.empty()) ProcessBatch(batch);
  }

  // Held sessions that the map, grown since, localises when their held scans are searched again
  // (ScanRegistrar::RelocaliseHeldSessions): their held scans are registered.
  void RelocaliseHeld() {
    if (held_.empty()) return;
    for (const mapping::ScanRegistrar::Relocalised& r : registrar_->RelocaliseHeldSessions()) {
      spdlog::info("map {}: session {} localised from its held scans ({})", map_name_, r.session,
                   r.detail);
      ReleaseHeld(r.session, r.held_index);
    }
  }

  // A scan refused now, kept for a retry once the map around `guess` (map frame) grows.
  void RememberRefused(const RegistrationJob& job, const Eigen::Vector3d& guess) {
    auto [it, inserted] = refused_.try_emplace(job.scan_id);
    RefusedScan& r = it->second;
    r.guess = guess;
    r.profile = ProfileOf(job.sensor_kind);
    r.map_grew = false;
    if (job.retry) ++r.attempts;
    if (inserted && refused_.size() > kMaxRetryScans) refused_.erase(refused_.begin());
  }

  // Retries, in upload order, the refused scans within the submap radius of a scan registered
  // since their last attempt (`registered_at`: the latest ones), each at most kMaxRetryAttempts
  // times. Those that register now are committed as a new version (their state moves from
  // UNREGISTERED to REGISTERED); the others keep their stored result.
  void RetryRefused(const std::vector<Eigen::Vector3d>& registered_at) {
    std::vector<int64_t> ids;
    for (auto it = refused_.begin(); it != refused_.end();) {
      RefusedScan& r = it->second;
      if (r.attempts >= kMaxRetryAttempts) {
        it = refused_.erase(it);  // refused for good
        continue;
      }
      const double radius = registrar_->options(r.profile).submap_radius_m;
      for (const Eigen::Vector3d& p : registered_at) {
        if ((p - r.guess).norm() <= radius) r.map_grew = true;
      }
      if (r.map_grew && ids.size() < options_.max_batch_scans) ids.push_back(it->first);
      ++it;
    }
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (stopping_ || ids.empty()) return;
    }
    auto scans = store_->ListScansById(map_name_, ids);
    if (!scans.ok()) {
      spdlog::warn("map {}: cannot load refused scans for a retry: {}", map_name_,
                   std::string(scans.status().message()));
      return;
    }
    std::vector<RegistrationJob> batch;
    for (const storage::ScanRecord& s : *scans) {
      RegistrationJob job = JobOf(s);
      if (job.cloud.empty()) {  // undecodable: it was not registered from this payload either
        refused_.erase(s.id);
        continue;
      }
      job.retry = true;
      refused_[s.id].map_grew = false;
      batch.push_back(std::move(job));
    }
    if (batch.empty()) return;
    spdlog::debug("map {}: retrying {} refused scans", map_name_, batch.size());
    ProcessBatch(batch);
  }

  const std::string map_name_;
  const MapWorkerOptions options_;
  const std::unique_ptr<storage::MapStore> store_;
  const storage::MapSettings settings_;

  std::mutex mu_;
  std::condition_variable work_;   // queue not empty, or stopping
  std::condition_variable space_;  // queue has space, or stopping
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  absl::Status abandoned_ ABSL_GUARDED_BY(mu_);  // Abandon's `why`; OK until then
  std::deque<RegistrationJob> queue_ ABSL_GUARDED_BY(mu_);
  // Scans found pending at start, with the on_done of a stream that re-sent one meanwhile.
  std::map<int64_t, std::function<void(const RegistrationOutcome&)>> recovering_
      ABSL_GUARDED_BY(mu_);
  // Scans the recovery pass is registering now, with the on_done of streams that sent one
  // meanwhile.
  std::map<int64_t, std::vector<std::function<void(const RegistrationOutcome&)>>>
      recovery_in_flight_ ABSL_GUARDED_BY(mu_);
  std::thread thread_;

  // Worker thread only.
  // A refused scan awaiting a retry (its payload is read back from the store then).
  struct RefusedScan {
    Eigen::Vector3d guess = Eigen::Vector3d::Zero();  // map frame, where it was tried
    int attempts = 0;                                 // retries so far
    int profile = 0;                                  // its sensor profile (ProfileOf)
    bool map_grew = false;  // a scan registered within the submap radius since the last try
  };
  std::map<int64_t, RefusedScan> refused_;  // by scan id (upload order)
  // Scans held until their registrar session is localised, in upload order, by that session.
  std::map<std::string, std::vector<int64_t>> held_;
  // Held scans of localised sessions still to be registered, in order (ReleaseStep).
  struct Release {
    std::string session;
    std::vector<int64_t> ids;
    bool newest_first = false;
  };
  std::deque<Release> releases_;
  std::unique_ptr<mapping::ScanRegistrar> registrar_;
  // The store failed under the worker: RollBack dropped its state, Resync reloads it.
  bool out_of_sync_ = false;
  std::chrono::milliseconds store_retry_wait_ = kStoreRetryInitialWait;
  size_t recovery_batch_scans_ = 1;  // the next recovery batch, at most (TakeRecoveryBatch)
  bool tof_main_ = true;             // the main profile is the ToF camera's (EnsureRegistrar)
  mapping::TileOptions tile_options_;
  std::map<core::TileKey, core::PointCloud> tiles_;  // current content of every tile, decoded
  // Free-space evidence of the scans registered since the worker started (none with
  // MapWorkerOptions::clear_free_space off), and the LOD 0 points it removed so far.
  std::unique_ptr<mapping::FreeSpaceMap> free_space_;
  size_t trail_points_removed_ = 0;
};

MapWorkerPool::MapWorkerPool(MapWorkerOptions options) : options_(std::move(options)) {}

MapWorkerPool::~MapWorkerPool() { Stop(); }

absl::StatusOr<std::shared_ptr<MapWorker>> MapWorkerPool::WorkerFor(const std::string& map_name) {
  std::lock_guard<std::mutex> lock(mu_);
  if (stopping_) return absl::UnavailableError("server is shutting down");
  if (auto it = closed_.find(map_name); it != closed_.end()) return it->second;
  if (auto it = workers_.find(map_name); it != workers_.end()) return it->second;
  if (options_.store == nullptr) return absl::FailedPreconditionError("map workers have no store");
  auto store = options_.store->OpenWriter();
  if (!store.ok()) return store.status();
  auto map = (*store)->GetMap(map_name);
  if (!map.ok()) return map.status();
  auto worker = std::make_shared<MapWorker>(map_name, options_, std::move(*store), map->settings);
  if (absl::Status s = worker->Start(); !s.ok()) return s;
  workers_[map_name] = worker;
  return worker;
}

absl::Status MapWorkerPool::Recover(storage::MapStore& reader) {
  auto maps = reader.ListMaps();
  if (!maps.ok()) return maps.status();
  for (const storage::MapRecord& map : *maps) {
    auto counts = reader.GetRegistrationCounts(map.name);
    if (!counts.ok()) return counts.status();
    if (counts->pending == 0) continue;
    if (auto w = WorkerFor(map.name); !w.ok()) {
      spdlog::error("map {}: worker did not start: {}", map.name,
                    std::string(w.status().message()));
    }
  }
  return absl::OkStatus();
}

absl::Status MapWorkerPool::Enqueue(RegistrationJob job) {
  auto worker = WorkerFor(job.map_name);
  if (!worker.ok()) {
    if (absl::IsUnavailable(worker.status()) || absl::IsAborted(worker.status())) {
      return worker.status();
    }
    return absl::InternalError(absl::StrCat("registration worker of map ", job.map_name,
                                            " did not start: ", worker.status().message()));
  }
  return (*worker)->Enqueue(std::move(job));
}

void MapWorkerPool::CloseMap(const std::string& map, const absl::Status& why) {
  std::shared_ptr<MapWorker> worker;
  {
    std::lock_guard<std::mutex> lock(mu_);
    closed_[map] = why;
    if (auto it = workers_.find(map); it != workers_.end()) {
      worker = std::move(it->second);
      workers_.erase(it);
    }
  }
  if (worker != nullptr) worker->Abandon(why);
  // The worker (its registrar, tiles and retry lists) goes with the last Enqueue holding it.
}

void MapWorkerPool::ReopenMap(const std::string& map) {
  std::lock_guard<std::mutex> lock(mu_);
  closed_.erase(map);
}

void MapWorkerPool::Stop() {
  // An Enqueue racing with Stop holds its worker (shared) and gets UNAVAILABLE from it.
  std::vector<std::shared_ptr<MapWorker>> workers;
  {
    std::lock_guard<std::mutex> lock(mu_);
    stopping_ = true;
    for (auto& [name, worker] : workers_) workers.push_back(worker);
  }
  for (const std::shared_ptr<MapWorker>& worker : workers) worker->Stop();
}

}  // namespace hybridmap::engine
