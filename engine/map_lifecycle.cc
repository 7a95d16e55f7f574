#include "engine/map_lifecycle.h"

#include <utility>

#include "absl/strings/str_cat.h"

namespace hybridmap::engine {

absl::Status MapLifecycle::BeingDeleted(const std::string& map) {
  return absl::AbortedError(absl::StrCat("map \"", map, "\" is being deleted"));
}

absl::StatusOr<uint64_t> MapLifecycle::Open(const std::string& map) {
  absl::MutexLock lock(&mu_);
  State& state = maps_[map];
  if (state.deleting) return BeingDeleted(map);
  ++state.streams;
  return state.generation;
}

void MapLifecycle::Close(const std::string& map) {
  absl::MutexLock lock(&mu_);
  auto it = maps_.find(map);
  if (it == maps_.end()) return;
  if (it->second.streams > 0) --it->second.streams;
  EraseIfIdle(it);
}

// Nobody holds the map's generation any more: its entry goes (a map name a caller made up
// costs memory only while its stream is open).
void MapLifecycle::EraseIfIdle(std::map<std::string, State>::iterator it) {
  const State& s = it->second;
  if (s.streams == 0 && s.writes == 0 && s.sessions.empty() && !s.deleting) maps_.erase(it);
}

void MapLifecycle::OpenSession(const std::string& map, const std::string& session) {
  absl::MutexLock lock(&mu_);
  ++maps_[map].sessions[session];
}

void MapLifecycle::CloseSession(const std::string& map, const std::string& session) {
  absl::MutexLock lock(&mu_);
  auto it = maps_.find(map);
  if (it == maps_.end()) return;
  auto open = it->second.sessions.find(session);
  if (open != it->second.sessions.end() && --open->second == 0) it->second.sessions.erase(open);
  EraseIfIdle(it);
}

std::set<std::string> MapLifecycle::OpenSessions(const std::string& map) const {
  absl::MutexLock lock(&mu_);
  std::set<std::string> out;
  auto it = maps_.find(map);
  if (it == maps_.end()) return out;
  for (const auto& [session, streams] : it->second.sessions) out.insert(session);
  return out;
}

absl::Status MapLifecycle::BeginWrite(const std::string& map, uint64_t generation) {
  absl::MutexLock lock(&mu_);
  auto it = maps_.find(map);
  if (it == maps_.end()) return absl::FailedPreconditionError("the stream did not open the map");
  State& state = it->second;
  if (state.deleting) return BeingDeleted(map);
  if (state.generation != generation) {
    return absl::NotFoundError(
        absl::StrCat("map \"", map, "\" was deleted while this stream uploaded to it"));
  }
  ++state.writes;
  return absl::OkStatus();
}

void MapLifecycle::EndWrite(const std::string& map) {
  absl::MutexLock lock(&mu_);
  auto it = maps_.find(map);
  if (it == maps_.end()) return;
  if (it->second.writes > 0) --it->second.writes;
  EraseIfIdle(it);
}

absl::Status MapLifecycle::CheckNotDeleted(const std::string& map, uint64_t generation) const {
  absl::MutexLock lock(&mu_);
  auto it = maps_.find(map);
  if (it == maps_.end() || it->second.generation == generation) return absl::OkStatus();
  return absl::NotFoundError(
      absl::StrCat("map \"", map, "\" was deleted while this stream uploaded to it"));
}

absl::Status MapLifecycle::BeginDelete(const std::string& map, bool force) {
  absl::MutexLock lock(&mu_);
  State& state = maps_[map];
  if (state.deleting) return BeingDeleted(map);
  if (state.streams > 0 && !force) {
    const size_t streams = state.streams;
    return absl::FailedPreconditionError(
        absl::StrCat("map \"", map, "\" has ", streams,
                     " open ingest stream(s); end them first, or force the deletion (they then "
                     "end with ABORTED or NOT_FOUND)"));
  }
  state.deleting = true;
  return absl::OkStatus();
}

void MapLifecycle::AwaitNoWrites(const std::string& map) {
  absl::MutexLock lock(&mu_);
  State& state = maps_[map];
  mu_.Await(absl::Condition(
      +[](State* s) { return s->writes == 0; }, &state));
}

void MapLifecycle::EndDelete(const std::string& map, bool deleted) {
  std::vector<Listener> listeners;
  {
    absl::MutexLock lock(&mu_);
    auto it = maps_.find(map);
    if (it == maps_.end()) return;
    it->second.deleting = false;
    if (deleted) {
      ++it->second.generation;
      listeners = listeners_;
    }
    EraseIfIdle(it);
  }
  for (const Listener& listener : listeners) listener(map);
}

void MapLifecycle::OnDeleted(Listener listener) {
  absl::MutexLock lock(&mu_);
  listeners_.push_back(std::move(listener));
}

size_t MapLifecycle::open_streams(const std::string& map) const {
  absl::MutexLock lock(&mu_);
  auto it = maps_.find(map);
  return it == maps_.end() ? 0 : it->second.streams;
}

}  // namespace hybridmap::engine
