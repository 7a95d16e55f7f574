// State the RPC handlers share. Owned by the daemon; handlers hold a const reference.
//
// Concurrency contract: RPC threads call the stores concurrently; each MapStore serialises its own
// calls. `writer` is the one connection that writes scans; `reader` answers queries so that reads
// never wait behind a writer's fsync (SQLite WAL). `draining` flips once, when shutdown begins.
#ifndef HYBRIDMAP_ENGINE_SERVICE_CONTEXT_H_
#define HYBRIDMAP_ENGINE_SERVICE_CONTEXT_H_

#include <atomic>
#include <string>
#include <vector>

#include "engine/ingest_limits.h"
#include "engine/map_lifecycle.h"
#include "engine/registration_queue.h"
#include "engine/writer_activity.h"
#include "storage/map_store.h"

namespace hybridmap::engine {

struct ServiceContext {
  storage::MapStore* writer = nullptr;   // not owned
  storage::MapStore* reader = nullptr;   // not owned
  RegistrationQueue* workers = nullptr;  // not owned; registers what `writer` stored
  IngestLimits limits;
  // The server's built-in model library (daemon option models_dir; empty: none), read at
  // start-up: metadata only. Uploaded models live in the store per map.
  std::string models_dir;
  std::vector<storage::ModelRecord> builtin_models;
  // Set when shutdown begins: no acknowledgement is sent after it.
  std::atomic<bool> draining{false};
  // Scans arriving or registrations outstanding: the query lane yields to them (query_lane.h).
  WriterActivity writer_activity;
  // The maps ingest streams write to, in step with their deletion (Admin.DeleteMap).
  MapLifecycle maps;
};

}  // namespace hybridmap::engine

#endif  // HYBRIDMAP_ENGINE_SERVICE_CONTEXT_H_
