// hybridmapd: the hybridmap server process. Thin: parse options, open the store, serve, drain.
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>
#include <pthread.h>
#include <spdlog/spdlog.h>

#include <CLI/CLI.hpp>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <fstream>
#include <memory>
#include <string>
#include <thread>

#include "absl/synchronization/mutex.h"
#include "engine/commit_listener.h"
#include "engine/hybrid_models.h"
#include "engine/hybrid_scheduler.h"
#include "engine/ingest_limits.h"
#include "engine/map_worker.h"
#include "engine/service_context.h"
#include "service/admin_service.h"
#include "service/daemon_options.h"
#include "service/ingest_service.h"
#include "service/query_service.h"
#include "storage/sqlite/sqlite_map_store.h"

namespace hybridmap {
namespace {

// Exit codes.
constexpr int kExitOk = 0;
constexpr int kExitUsage = 2;
constexpr int kExitStartup = 3;

bool WritePortFile(const std::string& path, int port) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::trunc);
    out << port << "\n";
    if (!out.good()) return false;
  }
  return std::rename(tmp.c_str(), path.c_str()) == 0;
}

std::shared_ptr<const storage::MapStoreBackend> OpenBackend(const service::DaemonOptions& o) {
  storage::SqliteOptions so;
  so.path = o.db;
  so.synchronous_full = o.durability == "full";
  return std::make_shared<storage::SqliteBackend>(so);
}

int Run(const service::DaemonOptions& options) {
  if (absl::Status s = service::ApplyMallocOptions(options); !s.ok()) {
    spdlog::warn("{}; glibc's defaults stay", std::string(s.message()));
  }
  spdlog::set_level(spdlog::level::from_str(options.log_level));
  const std::shared_ptr<const storage::MapStoreBackend> backend = OpenBackend(options);
  auto writer = backend->OpenWriter();
  if (!writer.ok()) {
    spdlog::error("cannot open database {}: {}", options.db,
                  std::string(writer.status().message()));
    return kExitStartup;
  }
  auto reader = backend->OpenReader();
  if (!reader.ok()) {
    spdlog::error("cannot open database {} for reading: {}", options.db,
                  std::string(reader.status().message()));
    return kExitStartup;
  }

  engine::ServiceContext context;
  context.writer = writer->get();
  context.reader = reader->get();
  context.limits = options.limits;
  // The query service first: its watch hub is told of every commit by the committers below, so
  // it outlives them.
  service::QueryServiceOptions query_options;
  query_options.store = backend;
  query_options.watch_poll_interval = std::chrono::milliseconds(options.watch_poll_ms);
  query_options.lane.threads = options.query_threads;
  query_options.lane.nice_increment = options.query_nice_increment;
  query_options.lane.writer_busy = [&context] { return context.writer_activity.Busy(); };
  query_options.lane.inline_when_idle = options.query_inline_when_idle;
  query_options.lane.share_while_writing = options.query_share_while_writing;
  auto query = service::QueryService::Create(&context, query_options);
  if (!query.ok()) {
    spdlog::error("cannot open database {} for queries: {}", options.db,
                  std::string(query.status().message()));
    return kExitStartup;
  }
  engine::WatchHub* hub = &(*query)->watch_hub();
  const engine::CommitListener on_commit = [hub](const std::string& map, core::Version version) {
    hub->Notify(map, version);
  };

  engine::MapWorkerOptions worker_options;
  worker_options.store = backend;
  worker_options.on_commit = on_commit;
  engine::MapWorkerPool workers(worker_options);
  if (absl::Status s = workers.Recover(**reader); !s.ok()) {
    spdlog::error("cannot resume registration: {}", std::string(s.message()));
    return kExitStartup;
  }
  context.workers = &workers;
  context.models_dir = options.models_dir;
  if (!options.models_dir.empty()) {
    auto builtin = engine::LoadBuiltinModels(options.models_dir);
    if (!builtin.ok()) {
      spdlog::error("cannot read the model library: {}", std::string(builtin.status().message()));
      return kExitStartup;
    }
    context.builtin_models = std::move(*builtin);
    spdlog::info("model library {}: {} built-in models", options.models_dir,
                 context.builtin_models.size());
  }
  // The background hybrid pass: its own thread and connections, below registration's priority.
  std::unique_ptr<engine::HybridScheduler> hybrid;
  if (options.hybrid_pass) {
    engine::HybridSchedulerOptions hybrid_options;
    hybrid_options.store = backend;
    hybrid_options.models_dir = options.models_dir;
    hybrid_options.settle_ms = options.hybrid_settle_ms;
    hybrid_options.on_commit = on_commit;
    hybrid = std::make_unique<engine::HybridScheduler>(
        hybrid_options, engine::PaperHybridBuilder(mapping::HybridOptions{}));
    if (absl::Status s = hybrid->Start(); !s.ok()) {
      // Serving goes on without it: registration and queries do not depend on the pass.
      spdlog::error("hybrid pass disabled: {}", std::string(s.message()));
      hybrid.reset();
    }
  }
  service::IngestService ingest(&context);
  service::AdminService admin(&context);
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  int port = 0;
  builder.AddListeningPort(options.listen, grpc::InsecureServerCredentials(), &port);
  builder.SetMaxReceiveMessageSize(static_cast<int>(engine::kMaxMessageBytes));
  builder.SetMaxSendMessageSize(static_cast<int>(engine::kMaxMessageBytes));
  builder.SetSyncServerOption(grpc::ServerBuilder::SyncServerOption::MAX_POLLERS,
                              options.grpc_max_pollers);
  builder.RegisterService(&ingest);
  builder.RegisterService(&admin);
  builder.RegisterService(query->get());
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  if (!server || port == 0) {
    spdlog::error("cannot listen on {}", options.listen);
    return kExitStartup;
  }
  spdlog::info("hybridmapd listening on port {} ({}), database {}", port, options.listen,
               options.db);
  if (!options.port_file.empty() && !WritePortFile(options.port_file, port)) {
    spdlog::error("cannot write port file {}", options.port_file);
    server->Shutdown();
    return kExitStartup;
  }

  // SIGTERM/SIGINT are blocked in every thread (set in main before any thread exists) and taken
  // here synchronously, so shutdown runs as ordinary code, not in a signal handler.
  std::thread signal_thread([&] {
    sigset_t set;
    sigemptyset(&set);
    sigaddset(&set, SIGTERM);
    sigaddset(&set, SIGINT);
    int sig = 0;
    sigwait(&set, &sig);
    spdlog::info("signal {} received: draining, no acknowledgement after this point", sig);
    context.draining.store(true);
    server->Shutdown(std::chrono::system_clock::now() +
                     std::chrono::milliseconds(options.shutdown_grace_ms));
  });
  server->Wait();
  signal_thread.join();
  workers.Stop();  // finishes each map's batch in progress; queued scans stay pending on disk
  if (hybrid) hybrid->Stop();  // finishes the pass in progress; the next start resumes
  spdlog::info("hybridmapd stopped; every acknowledged scan is committed");
  return kExitOk;
}

}  // namespace
}  // namespace hybridmap

int main(int argc, char** argv) {
  // Debian builds Abseil with the Mutex deadlock detector on: it records every lock acquisition in
  // a global graph (measured ~4x the cost of an uncontended lock), and gRPC takes absl::Mutex
  // locks many times per call. The daemon's lock order is reviewed, not discovered at run time.
  absl::SetMutexDeadlockDetectionMode(absl::OnDeadlockCycle::kIgnore);
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGTERM);
  sigaddset(&set, SIGINT);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);

  hybridmap::service::DaemonOptions options;
  CLI::App app{"hybridmapd: the hybridmap mapping server"};
  std::string config;
  std::string listen, db, port_file, log_level, durability, models_dir, hybrid_pass;
  int hybrid_settle_ms = -1;
  app.add_option("--config", config, "YAML config file (unknown keys are an error)")
      ->check(CLI::ExistingFile);
  app.add_option("--listen", listen, "address to listen on, host:port (port 0: any free port)");
  app.add_option("--db", db, "SQLite database file (created when absent)");
  app.add_option("--port-file", port_file, "write the bound port to this file once listening");
  app.add_option("--log-level", log_level, "trace|debug|info|warn|error");
  app.add_option("--durability", durability, "full (survive power loss) | normal (survive crash)");
  app.add_option("--models", models_dir,
                 "built-in model library (a models/ dir with library.json)");
  app.add_option("--hybrid-pass", hybrid_pass, "on|off: the background hybrid pass")
      ->check(CLI::IsMember({"on", "off"}));
  app.add_option("--hybrid-settle-ms", hybrid_settle_ms,
                 "wait this long after a registration commit before a hybrid pass");
  int watch_poll_ms = -1;
  app.add_option("--watch-poll-ms", watch_poll_ms,
                 "how often watchers poll for commits made by another process");
  int query_threads = -1, query_nice_increment = -1;
  app.add_option("--query-threads", query_threads,
                 "query RPCs run on this many threads below ingest's priority (0: on gRPC's)");
  app.add_option("--query-nice-increment", query_nice_increment,
                 "how far below the daemon's CPU priority the query threads run (nice, 0..19)");
  std::string query_inline_when_idle;
  app.add_option("--query-inline-when-idle", query_inline_when_idle,
                 "on|off: tile streams run on gRPC's threads while no scan arrives")
      ->check(CLI::IsMember({"on", "off"}));
  double query_share_while_writing = -1;
  app.add_option("--query-share-while-writing", query_share_while_writing,
                 "while scans arrive, query threads use at most this share of a core (1: no cap)");
  int grpc_max_pollers = -1;
  app.add_option("--grpc-max-pollers", grpc_max_pollers,
                 "gRPC sync-server threads kept polling between calls (more exit, 1..1024)");
  int malloc_trim_threshold_mb = -1;
  app.add_option("--malloc-trim-threshold-mb", malloc_trim_threshold_mb,
                 "return free heap memory to the kernel only above this many MiB (0: glibc's)");
  CLI11_PARSE(app, argc, argv);

  if (!config.empty()) {
    auto loaded = hybridmap::service::LoadDaemonConfig(config, options);
    if (!loaded.ok()) {
      std::fprintf(stderr, "hybridmapd: %s\n", std::string(loaded.status().message()).c_str());
      return hybridmap::kExitUsage;
    }
    options = *loaded;
  }
  if (!listen.empty()) options.listen = listen;
  if (!db.empty()) options.db = db;
  if (!port_file.empty()) options.port_file = port_file;
  if (!log_level.empty()) options.log_level = log_level;
  if (!durability.empty()) options.durability = durability;
  if (!models_dir.empty()) options.models_dir = models_dir;
  if (!hybrid_pass.empty()) options.hybrid_pass = hybrid_pass == "on";
  if (hybrid_settle_ms >= 0) options.hybrid_settle_ms = hybrid_settle_ms;
  if (watch_poll_ms >= 0) options.watch_poll_ms = watch_poll_ms;
  if (query_threads >= 0) options.query_threads = query_threads;
  if (query_nice_increment >= 0) options.query_nice_increment = query_nice_increment;
  if (!query_inline_when_idle.empty()) {
    options.query_inline_when_idle = query_inline_when_idle == "on";
  }
  if (query_share_while_writing >= 0) options.query_share_while_writing = query_share_while_writing;
  if (grpc_max_pollers >= 0) options.grpc_max_pollers = grpc_max_pollers;
  if (malloc_trim_threshold_mb >= 0) options.malloc_trim_threshold_mb = malloc_trim_threshold_mb;
  if (absl::Status s = hybridmap::service::ValidateDaemonOptions(options); !s.ok()) {
    std::fprintf(stderr, "hybridmapd: %s\n", std::string(s.message()).c_str());
    return hybridmap::kExitUsage;
  }
  return hybridmap::Run(options);
}
