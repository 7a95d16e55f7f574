#include "client/region_replica.h"

#include <grpcpp/channel.h>

#include <algorithm>
#include <filesystem>
#include <system_error>
#include <utility>

#include "absl/strings/str_cat.h"

namespace hybridmap::client {
namespace {

std::vector<core::Layer> EffectiveLayers(const std::vector<core::Layer>& layers) {
  return layers.empty() ? std::vector<core::Layer>{core::Layer::kPoints} : layers;
}

// Codes a retry cannot fix: the replica ends with them.
bool Permanent(const absl::Status& status) {
  switch (status.code()) {
    case absl::StatusCode::kNotFound:
    case absl::StatusCode::kInvalidArgument:
    case absl::StatusCode::kPermissionDenied:
    case absl::StatusCode::kUnauthenticated:
    case absl::StatusCode::kFailedPrecondition:
    case absl::StatusCode::kUnimplemented:
      return true;
    default:
      return false;
  }
}

absl::Status CheckOptions(const RegionReplicaOptions& options) {
  if (options.map_id.empty()) return absl::InvalidArgumentError("replica: no map id");
  if (options.lod < 0 || options.lod >= core::kLodCount) {
    return absl::InvalidArgumentError(
        absl::StrCat("replica: lod ", options.lod, " is not 0..", core::kLodCount - 1));
  }
  if (options.bbox.has_value() && (options.bbox->min.array() > options.bbox->max.array()).any()) {
    return absl::InvalidArgumentError("replica: the box's min is above its max");
  }
  return absl::OkStatus();
}

bool SameBox(const std::optional<BoundingBox>& a, const std::optional<BoundingBox>& b) {
  if (a.has_value() != b.has_value()) return false;
  return !a.has_value() || (a->min == b->min && a->max == b->max);
}

// FAILED_PRECONDITION when the directory's replica is of another region.
absl::Status CheckManifestMatches(const ReplicaManifest& manifest,
                                  const RegionReplicaOptions& options, const std::string& dir) {
  const bool same = manifest.map_id == options.map_id && manifest.lod == options.lod &&
                    manifest.layers == EffectiveLayers(options.layers) &&
                    SameBox(manifest.bbox, options.bbox);
  if (same) return absl::OkStatus();
  return absl::FailedPreconditionError(
      absl::StrCat(dir, " holds a replica of map '", manifest.map_id, "' at LOD ", manifest.lod,
                   " with other layers or another box; use an empty directory"));
}

ReplicaManifest ManifestOf(const RegionReplicaOptions& options, const ReplicaSnapshot& snapshot) {
  ReplicaManifest manifest;
  manifest.map_id = options.map_id;
  manifest.lod = options.lod;
  manifest.layers = EffectiveLayers(options.layers);
  manifest.bbox = options.bbox;
  manifest.version = snapshot.version;
  for (const auto& [key, tile] : *snapshot.tiles) {
    ReplicaTile entry{tile->key, tile->written_in_version, tile->content_hash, {}};
    for (const TilePartData& part : tile->parts) {
      entry.parts.push_back(TilePartData{part.codec, part.codec_version, part.point_count, {}});
    }
    manifest.tiles.push_back(std::move(entry));
  }
  return manifest;
}

}  // namespace

RegionReplica::RegionReplica(Client& client, RegionReplicaOptions options)
    : client_(client), options_(std::move(options)) {
  snapshot_.tiles = std::make_shared<const ReplicaTiles>();
}

RegionReplica::~RegionReplica() { Stop(); }

absl::Status RegionReplica::Start() {
  if (absl::Status s = CheckOptions(options_); !s.ok()) return s;
  if (thread_.joinable()) return absl::FailedPreconditionError("replica: already started");
  ReplicaSnapshot resumed{0, std::make_shared<const ReplicaTiles>()};
  if (!options_.directory.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(options_.directory, ec);
    if (ec) {
      return absl::InternalError(
          absl::StrCat("replica: cannot create ", options_.directory, ": ", ec.message()));
    }
    absl::StatusOr<ReplicaManifest> manifest = ReadReplicaManifest(options_.directory);
    if (manifest.ok()) {
      if (absl::Status s = CheckManifestMatches(*manifest, options_, options_.directory); !s.ok()) {
        return s;
      }
      resumed.version = manifest->version;
      resumed.tiles =
          std::make_shared<const ReplicaTiles>(LoadReplicaTiles(options_.directory, *manifest));
    } else if (!absl::IsNotFound(manifest.status())) {
      return manifest.status();
    }
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    snapshot_ = std::move(resumed);
    synchronised_ = false;
    stop_ = false;
    running_ = true;
    final_status_ = absl::OkStatus();
    last_error_ = absl::OkStatus();
  }
  persist_failed_ = false;
  canceller_ = std::make_shared<WatchCanceller>();
  thread_ = std::thread([this] { Run(); });
  return absl::OkStatus();
}

void RegionReplica::Stop() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  if (canceller_ != nullptr) canceller_->Cancel();
  if (thread_.joinable()) thread_.join();
}

ReplicaSnapshot RegionReplica::snapshot() const {
  std::lock_guard<std::mutex> lock(mu_);
  return snapshot_;
}

int64_t RegionReplica::version() const {
  std::lock_guard<std::mutex> lock(mu_);
  return snapshot_.version;
}

bool RegionReplica::WaitForVersion(int64_t version, std::chrono::milliseconds timeout) const {
  std::unique_lock<std::mutex> lock(mu_);
  return cv_.wait_for(
             lock, timeout,
             [&] { return (synchronised_ && snapshot_.version >= version) || !running_; }) &&
         synchronised_ && snapshot_.version >= version;
}

bool RegionReplica::running() const {
  std::lock_guard<std::mutex> lock(mu_);
  return running_;
}

absl::Status RegionReplica::final_status() const {
  std::lock_guard<std::mutex> lock(mu_);
  return final_status_;
}

absl::Status RegionReplica::last_error() const {
  std::lock_guard<std::mutex> lock(mu_);
  return last_error_;
}

bool RegionReplica::stopping() const {
  std::lock_guard<std::mutex> lock(mu_);
  return stop_;
}

bool RegionReplica::Sleep(std::chrono::milliseconds delay) {
  std::unique_lock<std::mutex> lock(mu_);
  return !cv_.wait_for(lock, delay, [&] { return stop_; });
}

void RegionReplica::Run() {
  Backoff backoff(options_.backoff);
  bool synced = false;
  absl::Status fatal;
  while (!stopping()) {
    absl::Status status = synced ? absl::OkStatus() : Synchronise(0, 0, {}, true);
    if (status.ok()) {
      synced = true;
      status = Follow();
      if (stopping()) break;
      if (status.ok()) status = absl::UnavailableError("the server ended the watch stream");
    }
    // Fell behind compaction: the known tiles make a resync cheap.
    if (absl::IsOutOfRange(status)) synced = false;
    if (Permanent(status) || persist_failed_) {
      fatal = status;
      break;
    }
    if (progress_) backoff.Reset();  // a synchronisation succeeded since the last failure
    progress_ = false;
    const std::chrono::milliseconds delay = backoff.Next();
    {
      std::lock_guard<std::mutex> lock(mu_);
      last_error_ = status;
    }
    if (on_error_) on_error_(status, delay);
    if (!Sleep(delay)) break;
    if (absl::IsUnavailable(status) && !AwaitConnection()) break;
  }
  std::lock_guard<std::mutex> lock(mu_);
  running_ = false;
  final_status_ = fatal;
  if (!fatal.ok()) last_error_ = fatal;
  cv_.notify_all();
}

bool RegionReplica::AwaitConnection() {
  const std::shared_ptr<grpc::Channel>& channel = client_.channel();
  if (channel == nullptr || options_.connect_wait.count() <= 0) return !stopping();
  // Our backoff paces the retries, not gRPC's reconnection backoff (which grows to 120 s): a
  // fresh connection attempt now, and a short wait for it before the next call.
  grpc::experimental::ChannelResetConnectionBackoff(channel.get());
  const auto until = std::chrono::system_clock::now() + options_.connect_wait;
  while (!stopping()) {
    const auto slice = std::min(until, std::chrono::system_clock::now() + kReplicaStopPoll);
    if (channel->WaitForConnected(slice) || std::chrono::system_clock::now() >= until) return true;
  }
  return false;
}

bool RegionReplica::Relevant(const MapEvent& event) const {
  const std::vector<core::Layer> layers = EffectiveLayers(options_.layers);
  return std::any_of(event.changed.begin(), event.changed.end(), [&](const core::TileKey& key) {
    return key.lod == options_.lod &&
           std::find(layers.begin(), layers.end(), key.layer) != layers.end();
  });
}

absl::Status RegionReplica::Follow() {
  WatchQuery query;
  query.map_id = options_.map_id;
  query.bbox = options_.bbox;
  query.layers = EffectiveLayers(options_.layers);
  query.from_version = version();
  query.canceller = canceller_;
  absl::Status sync_status;
  const absl::Status status = client_.WatchMap(query, [&](const MapEvent& event) {
    if (stopping()) return false;
    if (event.version <= version() || !Relevant(event)) return true;
    sync_status =
        Synchronise(event.version, event.created_ns, std::chrono::system_clock::now(), false);
    return sync_status.ok();
  });
  if (!sync_status.ok()) return sync_status;
  return status;
}

absl::Status RegionReplica::Synchronise(int64_t event_version, int64_t commit_ns,
                                        std::chrono::system_clock::time_point received,
                                        bool initial) {
  const ReplicaSnapshot current = snapshot();
  RegionQuery query;
  query.map_id = options_.map_id;
  query.bbox = options_.bbox;
  query.layers = EffectiveLayers(options_.layers);
  query.lod = options_.lod;
  for (const auto& [key, tile] : *current.tiles) query.known.push_back({key, tile->content_hash});
  absl::StatusOr<RegionUpdate> answer = client_.QueryRegion(query);
  if (!answer.ok()) return answer.status();
  if (answer->map_id != options_.map_id) {
    return absl::DataLossError(absl::StrCat("QueryRegion answered for map '", answer->map_id,
                                            "', not '", options_.map_id, "'"));
  }
  auto tiles = std::make_shared<ReplicaTiles>(*current.tiles);
  ReplicaUpdate update;
  update.from_version = current.version;
  update.version = answer->version;
  update.unchanged = answer->unchanged;
  update.initial = initial;
  update.event_version = event_version;
  update.commit_ns = commit_ns;
  update.event_received = received;
  for (const core::TileKey& key : answer->drop) {
    if (tiles->erase(key) > 0) update.removed.push_back(key);
  }
  std::vector<const ReplicaTile*> written;
  for (Tile& tile : answer->tiles) {
    (tiles->count(tile.key) > 0 ? update.changed : update.added).push_back(tile.key);
    auto held = std::make_shared<const ReplicaTile>(
        ReplicaTile{tile.key, tile.written_in_version, tile.content_hash, std::move(tile.parts)});
    written.push_back(held.get());
    (*tiles)[held->key] = std::move(held);
  }
  ReplicaSnapshot next{answer->version, std::move(tiles)};
  if (!options_.directory.empty()) {
    absl::Status s =
        WriteReplica(options_.directory, ManifestOf(options_, next), written, update.removed);
    if (!s.ok()) {
      persist_failed_ = true;
      return s;
    }
  }
  Publish(std::move(next), update);
  return absl::OkStatus();
}

void RegionReplica::Publish(ReplicaSnapshot next, const ReplicaUpdate& update) {
  const bool news = update.initial || update.version != update.from_version ||
                    !update.added.empty() || !update.changed.empty() || !update.removed.empty();
  {
    std::lock_guard<std::mutex> lock(mu_);
    snapshot_ = std::move(next);
    synchronised_ = true;
    last_error_ = absl::OkStatus();
  }
  progress_ = true;
  cv_.notify_all();
  if (news && on_update_) {
    ReplicaUpdate published = update;
    published.applied = std::chrono::system_clock::now();
    on_update_(published);
  }
}

absl::StatusOr<core::PointCloud> DecodeTilePoints(const ReplicaTile& tile,
                                                  const core::DracoDecodeLimits& limits) {
  core::PointCloud cloud;
  bool intensity = true;
  for (const TilePartData& part : tile.parts) {
    if (part.codec != core::kDracoCodecName) {
      return absl::InvalidArgumentError(absl::StrCat(
          "tile ", tile.key.ToString(), " is not a Draco point cloud (codec '", part.codec, "')"));
    }
    absl::StatusOr<core::PointCloud> decoded = core::DecodeDraco(part.data, limits);
    if (!decoded.ok()) {
      return absl::DataLossError(
          absl::StrCat("tile ", tile.key.ToString(), ": ", decoded.status().message()));
    }
    intensity = intensity && decoded->has_intensity();
    cloud.points.insert(cloud.points.end(), decoded->points.begin(), decoded->points.end());
    cloud.intensity.insert(cloud.intensity.end(), decoded->intensity.begin(),
                           decoded->intensity.end());
  }
  if (!intensity) cloud.intensity.clear();
  return cloud;
}

}  // namespace hybridmap::client
