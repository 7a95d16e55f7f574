// Test helper: a storage::MapStore that forwards every call to a real store and fails the calls a
// FaultPlan names, from the Nth on, with a chosen status (a database that becomes busy, damaged or
// broken in the middle of an answer); and a MapStoreBackend whose connections are such stores.
// Nothing else changes: a call the plan lets through is the real store's call, with its answer.
//
// Calls are named by their MapStore method ("GetTile", "ListScans", ...); the calls of a
// ReadSnapshot by "Snapshot." and its method ("Snapshot.GetTile"); the backend's by "OpenReader"
// and "OpenWriter". Every store and snapshot a FaultyBackend hands out shares its plan.
#ifndef HYBRIDMAP_STORAGE_TESTING_FAULTY_MAP_STORE_H_
#define HYBRIDMAP_STORAGE_TESTING_FAULTY_MAP_STORE_H_

#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"
#include "storage/map_store.h"

namespace hybridmap::storage::testing {

// Which calls fail. Thread-safe: the stores of one backend are called from many threads.
class FaultPlan {
 public:
  // The calls of `method` fail with `status` (not OK), from the `nth` one (1: the next) counted
  // from now; the calls before it are forwarded. Replaces an earlier fault of `method`.
  void FailFrom(const std::string& method, int nth, absl::Status status) {
    std::lock_guard<std::mutex> lock(mu_);
    faults_[method] = Fault{nth, std::move(status)};
  }
  // Every call is forwarded again.
  void Clear() {
    std::lock_guard<std::mutex> lock(mu_);
    faults_.clear();
  }
  // The calls of `method` that failed since its FailFrom (0 after Clear).
  int failures(const std::string& method) const {
    std::lock_guard<std::mutex> lock(mu_);
    const auto it = faults_.find(method);
    return it == faults_.end() ? 0 : it->second.failed;
  }
  // Every call of `method` so far, forwarded or failed.
  int calls(const std::string& method) const {
    std::lock_guard<std::mutex> lock(mu_);
    const auto it = calls_.find(method);
    return it == calls_.end() ? 0 : it->second;
  }

  // Counts one call of `method`: the status it fails with, or OK to forward it.
  absl::Status Enter(absl::string_view method) {
    std::lock_guard<std::mutex> lock(mu_);
    ++calls_[std::string(method)];
    const auto it = faults_.find(method);
    if (it == faults_.end() || ++it->second.seen < it->second.nth) return absl::OkStatus();
    ++it->second.failed;
    return it->second.status;
  }

 private:
  struct Fault {
    int nth = 1;
    absl::Status status;
    int seen = 0;  // calls since FailFrom
    int failed = 0;
  };
  mutable std::mutex mu_;
  std::map<std::string, Fault, std::less<>> faults_;
  std::map<std::string, int, std::less<>> calls_;
};

// `call` (the real store's call) unless `plan` fails `method`: then that status.
template <typename Call>
auto Forward(const std::shared_ptr<FaultPlan>& plan, absl::string_view method, Call call)
    -> decltype(call()) {
  if (absl::Status fault = plan->Enter(method); !fault.ok()) return fault;
  return call();
}

class FaultySnapshot final : public MapStore::ReadSnapshot {
 public:
  FaultySnapshot(std::unique_ptr<ReadSnapshot> real, std::shared_ptr<FaultPlan> plan)
      : ReadSnapshot(real->map(), real->versions()),
        real_(std::move(real)),
        plan_(std::move(plan)) {}

  absl::StatusOr<std::vector<TileInfo>> ListTiles(core::Layer layer, int lod, core::Version version,
                                                  const std::optional<TileBox>& box = {}) override {
    return Forward(plan_, "Snapshot.ListTiles",
                   [&] { return real_->ListTiles(layer, lod, version, box); });
  }
  absl::StatusOr<std::vector<std::optional<TileInfo>>> GetTileInfos(
      const std::vector<core::TileKey>& keys, core::Version version) override {
    return Forward(plan_, "Snapshot.GetTileInfos",
                   [&] { return real_->GetTileInfos(keys, version); });
  }
  absl::StatusOr<TileData> GetTile(const core::TileKey& key, core::Version version) override {
    return Forward(plan_, "Snapshot.GetTile", [&] { return real_->GetTile(key, version); });
  }

 private:
  const std::unique_ptr<ReadSnapshot> real_;
  const std::shared_ptr<FaultPlan> plan_;
};

class FaultyMapStore final : public MapStore {
 public:
  FaultyMapStore(std::unique_ptr<MapStore> real, std::shared_ptr<FaultPlan> plan)
      : real_(std::move(real)), plan_(std::move(plan)) {}

  using MapStore::CreateMap;
  absl::StatusOr<MapRecord> CreateMap(const std::string& name, const std::string& description,
                                      const MapSettings& settings) override {
    return Forward(plan_, "CreateMap",
                   [&] { return real_->CreateMap(name, description, settings); });
  }
  absl::Status SetMapSettings(const std::string& map_name, const MapSettings& settings) override {
    return Forward(plan_, "SetMapSettings",
                   [&] { return real_->SetMapSettings(map_name, settings); });
  }
  absl::StatusOr<std::vector<MapRecord>> ListMaps() override {
    return Forward(plan_, "ListMaps", [&] { return real_->ListMaps(); });
  }
  absl::StatusOr<MapRecord> GetMap(const std::string& name) override {
    return Forward(plan_, "GetMap", [&] { return real_->GetMap(name); });
  }
  absl::StatusOr<MapDeletion> DeleteMap(const std::string& map_name) override {
    return Forward(plan_, "DeleteMap", [&] { return real_->DeleteMap(map_name); });
  }
  absl::StatusOr<InsertResult> InsertScan(const ScanRecord& scan) override {
    return Forward(plan_, "InsertScan", [&] { return real_->InsertScan(scan); });
  }
  absl::StatusOr<SessionRecord> GetSession(const std::string& map_name,
                                           const std::string& session_name) override {
    return Forward(plan_, "GetSession", [&] { return real_->GetSession(map_name, session_name); });
  }
  absl::StatusOr<MapStats> GetMapStats(const std::string& map_name) override {
    return Forward(plan_, "GetMapStats", [&] { return real_->GetMapStats(map_name); });
  }
  absl::StatusOr<std::vector<ScanRecord>> ListScans(const std::string& map_name,
                                                    const std::string& session_name,
                                                    bool with_payload) override {
    return Forward(plan_, "ListScans",
                   [&] { return real_->ListScans(map_name, session_name, with_payload); });
  }
  absl::StatusOr<std::vector<ScanRecord>> ListScansById(const std::string& map_name,
                                                        const std::vector<int64_t>& ids) override {
    return Forward(plan_, "ListScansById", [&] { return real_->ListScansById(map_name, ids); });
  }
  absl::StatusOr<std::string> IntegrityCheck() override {
    return Forward(plan_, "IntegrityCheck", [&] { return real_->IntegrityCheck(); });
  }
  absl::StatusOr<int> SchemaVersion() override {
    return Forward(plan_, "SchemaVersion", [&] { return real_->SchemaVersion(); });
  }

  absl::StatusOr<core::Version> CommitVersion(const VersionCommit& commit) override {
    return Forward(plan_, "CommitVersion", [&] { return real_->CommitVersion(commit); });
  }
  absl::StatusOr<core::Version> LatestVersion(const std::string& map_name) override {
    return Forward(plan_, "LatestVersion", [&] { return real_->LatestVersion(map_name); });
  }
  absl::StatusOr<core::Version> OldestVersion(const std::string& map_name) override {
    return Forward(plan_, "OldestVersion", [&] { return real_->OldestVersion(map_name); });
  }
  absl::StatusOr<std::vector<VersionRecord>> ListVersions(const std::string& map_name) override {
    return Forward(plan_, "ListVersions", [&] { return real_->ListVersions(map_name); });
  }
  absl::StatusOr<std::vector<VersionRecord>> ListVersionsAfter(const std::string& map_name,
                                                               core::Version after,
                                                               size_t max_count) override {
    return Forward(plan_, "ListVersionsAfter",
                   [&] { return real_->ListVersionsAfter(map_name, after, max_count); });
  }
  absl::StatusOr<std::vector<TileInfo>> ListTiles(const std::string& map_name, core::Layer layer,
                                                  int lod, core::Version version,
                                                  const std::optional<TileBox>& box = {}) override {
    return Forward(plan_, "ListTiles",
                   [&] { return real_->ListTiles(map_name, layer, lod, version, box); });
  }
  absl::StatusOr<std::vector<std::optional<TileInfo>>> GetTileInfos(
      const std::string& map_name, const std::vector<core::TileKey>& keys,
      core::Version version) override {
    return Forward(plan_, "GetTileInfos",
                   [&] { return real_->GetTileInfos(map_name, keys, version); });
  }
  absl::StatusOr<std::unique_ptr<ReadSnapshot>> BeginRead(const std::string& map_name) override {
    if (absl::Status fault = plan_->Enter("BeginRead"); !fault.ok()) return fault;
    absl::StatusOr<std::unique_ptr<ReadSnapshot>> real = real_->BeginRead(map_name);
    if (!real.ok()) return real.status();
    return std::unique_ptr<ReadSnapshot>(new FaultySnapshot(std::move(*real), plan_));
  }
  absl::StatusOr<VersionRange> GetVersionRange(const std::string& map_name) override {
    return Forward(plan_, "GetVersionRange", [&] { return real_->GetVersionRange(map_name); });
  }
  absl::StatusOr<std::pair<MapRecord, VersionRange>> GetMapAndVersions(
      const std::string& map_name) override {
    return Forward(plan_, "GetMapAndVersions", [&] { return real_->GetMapAndVersions(map_name); });
  }
  absl::StatusOr<TileData> GetTile(const std::string& map_name, const core::TileKey& key,
                                   core::Version version) override {
    return Forward(plan_, "GetTile", [&] { return real_->GetTile(map_name, key, version); });
  }
  absl::StatusOr<std::vector<core::TileKey>> ListChangedTiles(const std::string& map_name,
                                                              core::Version version) override {
    return Forward(plan_, "ListChangedTiles",
                   [&] { return real_->ListChangedTiles(map_name, version); });
  }
  absl::StatusOr<std::vector<RegistrationRecord>> GetRegistrations(const std::string& map_name,
                                                                   const std::string& session_name,
                                                                   core::Version version) override {
    return Forward(plan_, "GetRegistrations",
                   [&] { return real_->GetRegistrations(map_name, session_name, version); });
  }
  absl::StatusOr<RegistrationCounts> GetRegistrationCounts(const std::string& map_name) override {
    return Forward(plan_, "GetRegistrationCounts",
                   [&] { return real_->GetRegistrationCounts(map_name); });
  }
  absl::StatusOr<CompactionResult> CompactHistory(const std::string& map_name,
                                                  core::Version keep_from_version) override {
    return Forward(plan_, "CompactHistory",
                   [&] { return real_->CompactHistory(map_name, keep_from_version); });
  }
  absl::StatusOr<core::Version> ForEachCurrentTile(
      const std::string& map_name, core::Layer layer, int lod,
      const std::function<absl::Status(const TileData&)>& visit) override {
    return Forward(plan_, "ForEachCurrentTile",
                   [&] { return real_->ForEachCurrentTile(map_name, layer, lod, visit); });
  }
  absl::StatusOr<std::vector<TileData>> ListCurrentTiles(const std::string& map_name,
                                                         core::Layer layer, int lod) override {
    return Forward(plan_, "ListCurrentTiles",
                   [&] { return real_->ListCurrentTiles(map_name, layer, lod); });
  }
  absl::StatusOr<std::vector<int64_t>> ListScansWithoutRegistration(
      const std::string& map_name) override {
    return Forward(plan_, "ListScansWithoutRegistration",
                   [&] { return real_->ListScansWithoutRegistration(map_name); });
  }

  absl::Status PutModel(const std::string& map_name, const ModelRecord& model,
                        bool replace) override {
    return Forward(plan_, "PutModel", [&] { return real_->PutModel(map_name, model, replace); });
  }
  absl::StatusOr<std::vector<ModelRecord>> ListModels(const std::string& map_name,
                                                      bool with_mesh) override {
    return Forward(plan_, "ListModels", [&] { return real_->ListModels(map_name, with_mesh); });
  }
  absl::StatusOr<ModelRecord> GetModel(const std::string& map_name,
                                       const std::string& model_id) override {
    return Forward(plan_, "GetModel", [&] { return real_->GetModel(map_name, model_id); });
  }
  absl::StatusOr<HybridState> GetHybridState(const std::string& map_name) override {
    return Forward(plan_, "GetHybridState", [&] { return real_->GetHybridState(map_name); });
  }
  absl::Status RecordHybridCovered(const std::string& map_name, core::Version source_version,
                                   int64_t rebuild_ns = 0) override {
    return Forward(plan_, "RecordHybridCovered", [&] {
      return real_->RecordHybridCovered(map_name, source_version, rebuild_ns);
    });
  }
  absl::StatusOr<core::Version> RequestHybridRebuild(const std::string& map_name) override {
    return Forward(plan_, "RequestHybridRebuild",
                   [&] { return real_->RequestHybridRebuild(map_name); });
  }

  absl::Status CreateAccessToken(const AccessTokenRecord& token) override {
    return Forward(plan_, "CreateAccessToken", [&] { return real_->CreateAccessToken(token); });
  }
  absl::StatusOr<AccessTokenRecord> GetAccessToken(const std::string& token_id) override {
    return Forward(plan_, "GetAccessToken", [&] { return real_->GetAccessToken(token_id); });
  }
  absl::StatusOr<std::vector<AccessTokenRecord>> ListAccessTokens() override {
    return Forward(plan_, "ListAccessTokens", [&] { return real_->ListAccessTokens(); });
  }
  absl::Status RevokeAccessToken(const std::string& token_id, int64_t revoked_ns) override {
    return Forward(plan_, "RevokeAccessToken",
                   [&] { return real_->RevokeAccessToken(token_id, revoked_ns); });
  }
  absl::Status TouchAccessToken(const std::string& token_id, int64_t used_ns) override {
    return Forward(plan_, "TouchAccessToken",
                   [&] { return real_->TouchAccessToken(token_id, used_ns); });
  }
  absl::StatusOr<int64_t> AppendAudit(const AuditRecord& record, size_t keep_rows) override {
    return Forward(plan_, "AppendAudit", [&] { return real_->AppendAudit(record, keep_rows); });
  }
  absl::Status SetAuditOutcome(int64_t id, const std::string& target, int code,
                               const std::string& message) override {
    return Forward(plan_, "SetAuditOutcome",
                   [&] { return real_->SetAuditOutcome(id, target, code, message); });
  }
  absl::Status BackupTo(const std::string& path) override {
    return Forward(plan_, "BackupTo", [&] { return real_->BackupTo(path); });
  }
  absl::StatusOr<std::vector<AuditRecord>> ListAudit(int64_t since_ns, size_t max_rows) override {
    return Forward(plan_, "ListAudit", [&] { return real_->ListAudit(since_ns, max_rows); });
  }

 private:
  const std::unique_ptr<MapStore> real_;
  const std::shared_ptr<FaultPlan> plan_;
};

// Connections of `real`, each a FaultyMapStore on `plan`.
class FaultyBackend final : public MapStoreBackend {
 public:
  FaultyBackend(std::shared_ptr<const MapStoreBackend> real, std::shared_ptr<FaultPlan> plan)
      : real_(std::move(real)), plan_(std::move(plan)) {}

  absl::StatusOr<std::unique_ptr<MapStore>> OpenWriter() const override {
    return Wrap("OpenWriter", [&] { return real_->OpenWriter(); });
  }
  absl::StatusOr<std::unique_ptr<MapStore>> OpenReader() const override {
    return Wrap("OpenReader", [&] { return real_->OpenReader(); });
  }
  std::string Describe() const override { return "faulty:" + real_->Describe(); }

 private:
  template <typename Open>
  absl::StatusOr<std::unique_ptr<MapStore>> Wrap(absl::string_view method, Open open) const {
    absl::StatusOr<std::unique_ptr<MapStore>> real = Forward(plan_, method, open);
    if (!real.ok()) return real.status();
    return std::unique_ptr<MapStore>(new FaultyMapStore(std::move(*real), plan_));
  }
  const std::shared_ptr<const MapStoreBackend> real_;
  const std::shared_ptr<FaultPlan> plan_;
};

}  // namespace hybridmap::storage::testing

#endif  // HYBRIDMAP_STORAGE_TESTING_FAULTY_MAP_STORE_H_
