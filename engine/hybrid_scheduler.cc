#include "engine/hybrid_scheduler.h"

#include <spdlog/spdlog.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <cerrno>
#include <set>

#include "absl/strings/str_cat.h"
#include "core/draco_codec.h"
#include "core/hybrid_codec.h"
#include "core/ply_mesh.h"
#include "engine/hybrid_models.h"

namespace hybridmap::engine {
namespace {

using Clock = std::chrono::steady_clock;

constexpr core::Layer kHybridLayers[] = {core::Layer::kStructure, core::Layer::kObjects,
                                         core::Layer::kMeshes, core::Layer::kClusters};

absl::Status Annotate(const absl::Status& s, const std::string& what) {
  return s.ok() ? s : absl::Status(s.code(), absl::StrCat(what, ": ", s.message()));
}

// LOD-0 points of the map at `version`, from the tiles `wanted` accepts (null: all).
absl::StatusOr<core::PointCloud> LoadPoints(storage::MapStore& store, const std::string& map,
                                            core::Version version, double edge,
                                            const TileFilter& wanted) {
  absl::StatusOr<std::vector<storage::TileInfo>> tiles =
      store.ListTiles(map, core::Layer::kPoints, 0, version);
  if (!tiles.ok()) return tiles.status();
  core::PointCloud cloud;
  core::DracoDecodeLimits limits;
  limits.max_bytes = storage::kMaxTilePartBytes;
  for (const storage::TileInfo& info : *tiles) {
    const Eigen::Vector2f lo(static_cast<float>(info.key.ix * edge),
                             static_cast<float>(info.key.iy * edge));
    if (wanted && !wanted(lo, lo + Eigen::Vector2f::Constant(static_cast<float>(edge)))) continue;
    absl::StatusOr<storage::TileData> tile = store.GetTile(map, info.key, version);
    if (!tile.ok()) return tile.status();
    for (const storage::TilePart& part : tile->parts) {
      absl::StatusOr<core::PointCloud> decoded = core::DecodeDraco(part.payload, limits);
      if (!decoded.ok()) return Annotate(decoded.status(), info.key.ToString());
      cloud.points.insert(cloud.points.end(), decoded->points.begin(), decoded->points.end());
    }
  }
  return cloud;
}

// The hybrid layers at `version`, and the content hash of every hybrid tile.
absl::Status LoadHybrid(storage::MapStore& store, const std::string& map, core::Version version,
                        core::HybridMap* out, std::map<core::TileKey, uint64_t>* hashes) {
  for (core::Layer layer : kHybridLayers) {
    absl::StatusOr<std::vector<storage::TileInfo>> tiles = store.ListTiles(map, layer, 0, version);
    if (!tiles.ok()) return tiles.status();
    for (const storage::TileInfo& info : *tiles) {
      (*hashes)[info.key] = info.content_hash;
      absl::StatusOr<storage::TileData> tile = store.GetTile(map, info.key, version);
      if (!tile.ok()) return tile.status();
      for (const storage::TilePart& part : tile->parts) {
        if (absl::Status s = core::DecodeHybridPayload(part.payload, {}, out); !s.ok()) {
          return Annotate(s, info.key.ToString());
        }
      }
    }
  }
  return absl::OkStatus();
}

// The boxes of the LOD-0 point tiles changed in versions (after, upto], one per tile; empty
// when none.
absl::StatusOr<std::vector<Eigen::AlignedBox3f>> DirtyBoxes(storage::MapStore& store,
                                                            const std::string& map,
                                                            core::Version after, core::Version upto,
                                                            double edge) {
  std::set<core::TileKey> changed;
  for (core::Version v = after + 1; v <= upto; ++v) {
    absl::StatusOr<std::vector<core::TileKey>> keys = store.ListChangedTiles(map, v);
    if (!keys.ok()) return keys.status();
    for (const core::TileKey& k : *keys) {
      if (k.layer == core::Layer::kPoints && k.lod == 0) changed.insert(k);
    }
  }
  std::vector<Eigen::AlignedBox3f> boxes;
  for (const core::TileKey& k : changed) {
    const Eigen::Vector3f lo(static_cast<float>(k.ix * edge), static_cast<float>(k.iy * edge),
                             static_cast<float>(k.iz * edge));
    boxes.emplace_back(lo, lo + Eigen::Vector3f::Constant(static_cast<float>(edge)));
  }
  return boxes;
}

std::string LibraryKey(const std::vector<storage::ModelRecord>& uploaded) {
  std::string key;
  for (const auto& m : uploaded) absl::StrAppend(&key, m.model_id, "@", m.uploaded_ns, ";");
  return key;
}

}  // namespace

HybridBuilder PaperHybridBuilder(const mapping::HybridOptions& options) {
  return [options](const HybridPassInput& in) -> absl::StatusOr<core::HybridMap> {
    const bool have_previous =
        in.previous != nullptr && (!in.previous->planes.empty() || !in.previous->clusters.empty());
    if (in.dirty.has_value() && have_previous) {
      absl::StatusOr<mapping::HybridUpdateRegion> region =
          mapping::PlanHybridUpdate(*in.dirty, *in.previous, options);
      if (!region.ok()) return region.status();
      absl::StatusOr<core::PointCloud> points =
          in.load_points([&](const Eigen::Vector2f& lo, const Eigen::Vector2f& hi) {
            return region->ReadsAny(lo, hi);
          });
      if (!points.ok()) return points.status();
      return mapping::UpdateHybridMap(*points, *in.dirty, *in.previous, *in.library, options);
    }
    absl::StatusOr<core::PointCloud> points = in.load_points(nullptr);
    if (!points.ok()) return points.status();
    return mapping::BuildHybridMap(*points, *in.library, options, nullptr,
                                   have_previous ? in.previous : nullptr);
  };
}

HybridScheduler::HybridScheduler(HybridSchedulerOptions options, HybridBuilder builder)
    : options_(std::move(options)), builder_(std::move(builder)) {}

HybridScheduler::~HybridScheduler() { Stop(); }

absl::Status HybridScheduler::Start() {
  if (options_.store == nullptr) return absl::FailedPreconditionError("hybrid pass has no store");
  absl::StatusOr<std::unique_ptr<storage::MapStore>> writer = options_.store->OpenWriter();
  if (!writer.ok()) return writer.status();
  absl::StatusOr<std::unique_ptr<storage::MapStore>> reader = options_.store->OpenReader();
  if (!reader.ok()) return reader.status();
  writer_ = std::move(*writer);
  reader_ = std::move(*reader);
  {
    std::lock_guard<std::mutex> lock(mu_);
    stopping_ = false;
  }
  if (options_.background) thread_ = std::thread([this] { Loop(); });
  return absl::OkStatus();
}

void HybridScheduler::Stop() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stopping_ = true;
  }
  wake_.notify_all();
  if (thread_.joinable()) thread_.join();
}

absl::Status HybridScheduler::Poll() {
  absl::StatusOr<std::vector<storage::MapRecord>> maps = reader_->ListMaps();
  if (!maps.ok()) return maps.status();
  const Clock::time_point now = Clock::now();
  // A deleted map (Admin.DeleteMap) leaves nothing behind here: its clock and library go.
  std::set<std::string> listed;
  for (const storage::MapRecord& map : *maps) listed.insert(map.name);
  for (auto it = clocks_.begin(); it != clocks_.end();) {
    it = listed.count(it->first) ? std::next(it) : clocks_.erase(it);
  }
  for (auto it = libraries_.begin(); it != libraries_.end();) {
    it = listed.count(it->first) ? std::next(it) : libraries_.erase(it);
  }
  for (const storage::MapRecord& map : *maps) {
    absl::StatusOr<storage::HybridState> state = reader_->GetHybridState(map.name);
    if (!state.ok()) return state.status();
    MapClock& clock = clocks_[map.name];
    if (state->latest_version == 0 || state->current()) {
      clock = MapClock{state->latest_version, {}, {}, clock.retry_after};
      continue;
    }
    // A commit since the last poll, a restart, or a rebuild requested (Admin.RebuildHybrid) of a
    // map whose layers were current: behind, and no pass scheduled yet.
    if (state->latest_version != clock.seen || !clock.last_change) {
      clock.seen = state->latest_version;
      clock.last_change = now;
      if (!clock.first_change) clock.first_change = now;
    }
  }
  return absl::OkStatus();
}

void HybridScheduler::Loop() {
  // Below registration: the pass may take seconds of CPU, registration must keep its rate.
  const auto tid = static_cast<id_t>(syscall(SYS_gettid));
  errno = 0;
  const int nice_now = getpriority(PRIO_PROCESS, tid);
  if (errno == 0 && setpriority(PRIO_PROCESS, tid, nice_now + options_.nice_increment) != 0) {
    spdlog::warn("hybrid pass: cannot lower the thread's priority");
  }
  // The library (view signatures) may take a while: here, not in Start, so serving starts now.
  if (absl::Status s = LoadBuiltinLibrary(); !s.ok()) {
    spdlog::error("hybrid pass disabled: {}", std::string(s.message()));
    return;
  }
  while (true) {
    {
      std::unique_lock<std::mutex> lock(mu_);
      wake_.wait_for(lock, std::chrono::milliseconds(options_.poll_ms),
                     [this] { return stopping_; });
      if (stopping_) return;
    }
    if (absl::Status s = Poll(); !s.ok()) {
      spdlog::warn("hybrid pass: cannot read map state: {}", std::string(s.message()));
      continue;
    }
    const Clock::time_point now = Clock::now();
    for (auto& [name, clock] : clocks_) {
      if (!clock.last_change) continue;
      if (clock.retry_after && now < *clock.retry_after) continue;
      const bool settled =
          now - *clock.last_change >= std::chrono::milliseconds(options_.settle_ms);
      const bool overdue =
          now - *clock.first_change >= std::chrono::milliseconds(options_.max_delay_ms);
      if (!settled && !overdue) continue;
      absl::StatusOr<HybridPassReport> report = Pass(name);
      if (!report.ok()) {
        spdlog::error("map \"{}\": hybrid pass failed (retry in {} ms): {}", name,
                      options_.retry_ms, std::string(report.status().message()));
        clock.retry_after = Clock::now() + std::chrono::milliseconds(options_.retry_ms);
        continue;
      }
      clock.retry_after.reset();
      clock.first_change.reset();
      clock.last_change.reset();
      {
        std::lock_guard<std::mutex> lock(mu_);
        if (stopping_) return;
      }
    }
  }
}

absl::Status HybridScheduler::LoadBuiltinLibrary() {
  if (options_.models_dir.empty() || builtin_loaded_) return absl::OkStatus();
  const Clock::time_point start = Clock::now();
  absl::StatusOr<mapping::RecognitionLibrary> lib =
      mapping::RecognitionLibrary::Load(options_.models_dir);
  if (!lib.ok()) return Annotate(lib.status(), "hybrid pass library " + options_.models_dir);
  builtin_ = std::move(*lib);
  builtin_loaded_ = true;
  spdlog::info("hybrid pass: {} library models from {} in {:.1f} s", builtin_.models().size(),
               options_.models_dir, std::chrono::duration<double>(Clock::now() - start).count());
  return absl::OkStatus();
}

absl::StatusOr<HybridPassReport> HybridScheduler::RunPassNow(const std::string& map_name) {
  if (!writer_) return absl::FailedPreconditionError("scheduler not started");
  if (options_.background) {
    return absl::FailedPreconditionError("RunPassNow needs background = false");
  }
  if (absl::Status s = LoadBuiltinLibrary(); !s.ok()) return s;
  return Pass(map_name);
}

absl::StatusOr<const mapping::RecognitionLibrary*> HybridScheduler::LibraryFor(
    const std::string& map_name) {
  absl::StatusOr<std::vector<storage::ModelRecord>> uploaded =
      reader_->ListModels(map_name, /*with_mesh=*/false);
  if (!uploaded.ok()) return uploaded.status();
  const std::string key = LibraryKey(*uploaded);
  auto it = libraries_.find(map_name);
  if (it != libraries_.end() && it->second.key == key) return &it->second.library;
  MapLibrary lib{key, builtin_};
  for (const storage::ModelRecord& m : *uploaded) {
    absl::StatusOr<storage::ModelRecord> full = reader_->GetModel(map_name, m.model_id);
    if (!full.ok()) return full.status();
    absl::StatusOr<core::TriangleMesh> mesh =
        core::ParsePlyMesh(full->mesh, kMaxUploadVertices, kMaxUploadTriangles);
    if (!mesh.ok()) return Annotate(mesh.status(), "uploaded model " + m.model_id);
    mapping::ModelMesh model{mesh->vertices, mesh->triangles};
    if (absl::Status s = lib.library.AddModel(m.model_id, m.class_name, model); !s.ok()) {
      return Annotate(s, "uploaded model " + m.model_id);
    }
  }
  libraries_[map_name] = std::move(lib);
  return &libraries_[map_name].library;
}

namespace {

// What a pass starts from: the hybrid layers at the source version and the content hash of each
// of their tiles; unless the pass is full, the boxes of the point tiles changed since the last
// pass (empty: no point changed).
struct PassStart {
  core::HybridMap previous;
  std::map<core::TileKey, uint64_t> hashes;
  std::optional<std::vector<Eigen::AlignedBox3f>> dirty;
};

// Reads what a pass over state.latest_version starts from; sets report->rebuild and ->full.
absl::Status StartPass(storage::MapStore& reader, const std::string& map_name,
                       const storage::MapRecord& map, const storage::HybridState& state,
                       core::Version oldest, HybridPassReport* report, PassStart* out) {
  const core::Version source = state.latest_version;
  if (absl::Status s = LoadHybrid(reader, map_name, source, &out->previous, &out->hashes);
      !s.ok()) {
    return s;
  }
  // Incremental when the last pass's source is still readable history; else the whole map.
  // A requested rebuild is a full pass whatever the history (docs/hybrid.md, "Rebuilds").
  report->rebuild = state.rebuild_requested_ns > 0;
  report->full = report->rebuild || state.source_version == 0 || state.source_version < oldest ||
                 out->hashes.empty();
  if (report->full) return absl::OkStatus();
  absl::StatusOr<std::vector<Eigen::AlignedBox3f>> boxes =
      DirtyBoxes(reader, map_name, state.source_version, source, map.settings.tile_edge_m);
  if (!boxes.ok()) return boxes.status();
  out->dirty = *std::move(boxes);
  return absl::OkStatus();
}

// The tiles of `result` as a version commit against the stored hybrid tiles (`hashes`): a tile
// is put when its bytes differ from the stored one's, a stored tile not written is removed.
absl::StatusOr<storage::VersionCommit> EncodeCommit(
    const core::HybridMap& result, double tile_edge_m,
    const std::map<core::TileKey, uint64_t>& hashes) {
  core::HybridEncodeOptions encode;
  encode.tile_edge_m = tile_edge_m;
  encode.target_part_bytes = storage::kTargetTilePartBytes;
  absl::StatusOr<std::vector<core::HybridTile>> tiles = core::EncodeHybridTiles(result, encode);
  if (!tiles.ok()) return Annotate(tiles.status(), "encoding the hybrid layers");

  storage::VersionCommit commit;
  std::set<core::TileKey> written;
  for (core::HybridTile& tile : *tiles) {
    storage::TileWrite write;
    write.key = tile.key;
    for (core::HybridTilePart& part : tile.parts) {
      write.parts.push_back({core::kHybridCodecName, core::kHybridCodecVersion, part.point_count,
                             std::move(part.payload)});
    }
    written.insert(tile.key);
    auto old = hashes.find(tile.key);
    if (old != hashes.end() && old->second == storage::TileContentHash(write.parts)) continue;
    commit.put_tiles.push_back(std::move(write));
  }
  for (const auto& [key, hash] : hashes) {
    if (!written.count(key)) commit.remove_tiles.push_back(key);
  }
  return commit;
}

// Commits `commit`; when it changes no tile, only records that its source version is covered.
// Returns the version committed, 0 when none.
absl::StatusOr<core::Version> CommitOrRecordCovered(storage::MapStore& writer,
                                                    const storage::VersionCommit& commit) {
  if (commit.put_tiles.empty() && commit.remove_tiles.empty()) {
    if (absl::Status s = writer.RecordHybridCovered(commit.map_name, commit.hybrid_source_version,
                                                    commit.hybrid_rebuild_ns);
        !s.ok()) {
      return s;
    }
    return 0;
  }
  absl::StatusOr<core::Version> v = writer.CommitVersion(commit);
  if (!v.ok()) return Annotate(v.status(), "committing the hybrid pass");
  return *v;
}

void LogPass(const HybridPassReport& report, const core::HybridMap& result) {
  spdlog::info(
      "map \"{}\": hybrid pass over version {} ({}, {} points) -> {} planes, {} objects, {} "
      "meshes, {} clusters; version {} ({} tiles put, {} removed) in {:.2f} s",
      report.map_name, report.source_version,
      report.rebuild ? "full, requested" : (report.full ? "full" : "dirty region"),
      report.input_points, result.planes.size(), result.objects.size(), result.meshes.size(),
      result.clusters.size(), report.committed_version, report.tiles_put, report.tiles_removed,
      report.seconds);
}

}  // namespace

absl::StatusOr<HybridPassReport> HybridScheduler::Pass(const std::string& map_name) {
  const Clock::time_point start = Clock::now();
  HybridPassReport report;
  report.map_name = map_name;
  absl::StatusOr<storage::MapRecord> map = reader_->GetMap(map_name);
  if (!map.ok()) return map.status();
  absl::StatusOr<storage::HybridState> state = reader_->GetHybridState(map_name);
  if (!state.ok()) return state.status();
  const core::Version source = state->latest_version;
  report.source_version = source;
  if (source == 0 || state->current()) return report;
  absl::StatusOr<core::Version> oldest = reader_->OldestVersion(map_name);
  if (!oldest.ok()) return oldest.status();

  PassStart in;
  if (absl::Status s = StartPass(*reader_, map_name, *map, *state, *oldest, &report, &in);
      !s.ok()) {
    return s;
  }
  if (in.dirty.has_value() && in.dirty->empty()) {
    // Only versions without point changes since the last pass.
    if (absl::Status s = writer_->RecordHybridCovered(map_name, source); !s.ok()) return s;
    ++passes_done_;
    return report;
  }
  absl::StatusOr<const mapping::RecognitionLibrary*> library = LibraryFor(map_name);
  if (!library.ok()) return library.status();
  const double edge = map->settings.tile_edge_m;
  PointLoader load = [&](const TileFilter& wanted) -> absl::StatusOr<core::PointCloud> {
    absl::StatusOr<core::PointCloud> points = LoadPoints(*reader_, map_name, source, edge, wanted);
    if (points.ok()) report.input_points += points->size();
    return points;
  };

  absl::StatusOr<core::HybridMap> result =
      builder_(HybridPassInput{load, &in.previous, in.dirty, *library});
  if (!result.ok()) return result.status();

  absl::StatusOr<storage::VersionCommit> commit =
      EncodeCommit(*result, map->settings.tile_edge_m, in.hashes);
  if (!commit.ok()) return commit.status();
  commit->map_name = map_name;
  commit->cause = kHybridPassCause;
  commit->hybrid_source_version = source;
  commit->hybrid_rebuild_ns = state->rebuild_requested_ns;
  report.tiles_put = commit->put_tiles.size();
  report.tiles_removed = commit->remove_tiles.size();
  // The map may have been deleted and made again under its name while the pass ran: these
  // layers are not the new map's.
  absl::StatusOr<storage::MapRecord> still = writer_->GetMap(map_name);
  if (!still.ok()) return still.status();
  if (still->id != map->id) {
    return absl::AbortedError(absl::StrCat("map \"", map_name, "\" was deleted during the pass"));
  }
  absl::StatusOr<core::Version> committed = CommitOrRecordCovered(*writer_, *commit);
  if (!committed.ok()) return committed.status();
  report.committed_version = *committed;
  if (*committed != 0 && options_.on_commit) options_.on_commit(map_name, *committed);
  ++passes_done_;
  report.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  LogPass(report, *result);
  return report;
}

}  // namespace hybridmap::engine
