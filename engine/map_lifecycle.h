// Which maps ingest streams are writing to, and the deletion of a map (Admin.DeleteMap) in step
// with them.
//
// A stream opens a map with its first scan header for it and closes it when the stream ends;
// each scan it stores is one write (from storing the scan to handing it to the map's worker). A
// deletion refuses while streams have the map open, unless forced; it then stops new streams and
// writes of the map (ABORTED), waits for the writes under way, and, once the store has deleted
// the map, tells the engine's caches to forget it (OnDeleted). A stream that had the map open
// then finds it deleted (NOT_FOUND) at its next scan or at its end: it never writes into a map
// made again under the same name.
//
// Thread safety: every method may be called from any thread.
#ifndef HYBRIDMAP_ENGINE_MAP_LIFECYCLE_H_
#define HYBRIDMAP_ENGINE_MAP_LIFECYCLE_H_

#include <cstdint>
#include <functional>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"

namespace hybridmap::engine {

class MapLifecycle {
 public:
  using Listener = std::function<void(const std::string& map)>;

  // A stream starts using `map`: the map's generation (deletions so far), to give to Write.
  // ABORTED while the map is being deleted.
  absl::StatusOr<uint64_t> Open(const std::string& map);
  void Close(const std::string& map);
  // A stream that opened `map` uploads to `session` of it (Admin.ListSessions: open), until
  // CloseSession.
  void OpenSession(const std::string& map, const std::string& session);
  void CloseSession(const std::string& map, const std::string& session);
  // The sessions of `map` open now.
  std::set<std::string> OpenSessions(const std::string& map) const;
  // One scan of a stream that opened `map` at `generation`: ABORTED while the map is being
  // deleted, NOT_FOUND once it was deleted since. EndWrite after each OK.
  absl::Status BeginWrite(const std::string& map, uint64_t generation);
  void EndWrite(const std::string& map);
  // NOT_FOUND when `map` was deleted since `generation`, else OK.
  absl::Status CheckNotDeleted(const std::string& map, uint64_t generation) const;

  // A deletion of `map` begins: FAILED_PRECONDITION while streams have it open (unless
  // `force`), ABORTED while another deletion of it runs. Then new streams and writes of the map
  // are refused until EndDelete.
  absl::Status BeginDelete(const std::string& map, bool force);
  // Blocks until no write of `map` is under way (after BeginDelete).
  void AwaitNoWrites(const std::string& map);
  // The deletion ends; `deleted`: the store deleted the map (the listeners are told; streams
  // that had it open find it deleted).
  void EndDelete(const std::string& map, bool deleted);

  // Called with the name of every deleted map, after the store deleted it.
  void OnDeleted(Listener listener);
  size_t open_streams(const std::string& map) const;

 private:
  struct State {
    size_t streams = 0;
    size_t writes = 0;
    std::map<std::string, size_t> sessions;  // open ones, by the streams uploading to them
    uint64_t generation = 0;
    bool deleting = false;
  };
  static absl::Status BeingDeleted(const std::string& map);
  void EraseIfIdle(std::map<std::string, State>::iterator it) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  mutable absl::Mutex mu_;
  std::map<std::string, State> maps_ ABSL_GUARDED_BY(mu_);
  std::vector<Listener> listeners_ ABSL_GUARDED_BY(mu_);
};

}  // namespace hybridmap::engine

#endif  // HYBRIDMAP_ENGINE_MAP_LIFECYCLE_H_
