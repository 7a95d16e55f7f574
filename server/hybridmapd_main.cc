// hybridmapd: the hybridmap server process. Thin: parse options, open the store, serve, drain.
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>
#include <pthread.h>
#include <spdlog/spdlog.h>

#include <CLI/CLI.hpp>
#include <chrono>
#include <csignal>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "absl/synchronization/mutex.h"
#include "core/data_dirs.h"
#include "engine/commit_listener.h"
#include "engine/hybrid_models.h"
#include "engine/hybrid_scheduler.h"
#include "engine/ingest_limits.h"
#include "engine/map_worker.h"
#include "engine/service_context.h"
#include "service/access_control.h"
#include "service/access_service.h"
#include "service/access_token.h"
#include "service/admin_service.h"
#include "service/daemon_options.h"
#include "service/ingest_service.h"
#include "service/query_service.h"
#include "service/reflection_gate.h"
#include "service/server_security.h"
#include "storage/postgres/postgres_map_store.h"
#include "storage/postgres/writer_lock.h"
#include "storage/sqlite/process_lock.h"
#include "storage/sqlite/sqlite_map_store.h"

namespace hybridmap {
namespace {

// Exit codes.
constexpr int kExitOk = 0;
constexpr int kExitUsage = 2;
// --models none: no built-in model library (only uploaded models are recognised).
constexpr char kNoModels[] = "none";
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

// The deployment's store: PostgreSQL with --store, else the SQLite file of --db (durability from
// --durability).
std::shared_ptr<const storage::MapStoreBackend> OpenBackend(const service::DaemonOptions& o) {
  if (!o.store.empty()) return std::make_shared<storage::PostgresBackend>(o.store);
  storage::SqliteOptions so;
  so.path = o.db;
  so.synchronous_full = o.durability == "full";
  return std::make_shared<storage::SqliteBackend>(so);
}

// One writer process per database, held while the result lives: the SQLite file's lock file, or
// the PostgreSQL database's advisory lock.
absl::StatusOr<std::shared_ptr<void>> LockDatabase(const service::DaemonOptions& options) {
  if (!options.store.empty()) {
    absl::StatusOr<std::unique_ptr<storage::PostgresWriterLock>> lock =
        storage::PostgresWriterLock::Acquire(options.store);
    if (!lock.ok()) return lock.status();
    return std::shared_ptr<void>(std::move(*lock));
  }
  absl::StatusOr<std::unique_ptr<storage::ProcessLock>> lock =
      storage::ProcessLock::Acquire(options.db);
  if (!lock.ok()) return lock.status();
  return std::shared_ptr<void>(std::move(*lock));
}

// Where Admin.Backup writes: --backup-dir, else "<db>.backups" beside an SQLite file; none by
// default for PostgreSQL (its store refuses backups, naming pg_dump: docs/storage.md).
std::string BackupDir(const service::DaemonOptions& options) {
  if (!options.backup_dir.empty() || !options.store.empty()) return options.backup_dir;
  return options.db + ".backups";
}

// The writer's and the reader's connection to the database; false (logged) when one fails.
bool OpenStores(const storage::MapStoreBackend& backend, std::unique_ptr<storage::MapStore>* writer,
                std::unique_ptr<storage::MapStore>* reader) {
  auto opened_writer = backend.OpenWriter();
  if (!opened_writer.ok()) {
    spdlog::error("cannot open database {}: {}", backend.Describe(),
                  std::string(opened_writer.status().message()));
    return false;
  }
  auto opened_reader = backend.OpenReader();
  if (!opened_reader.ok()) {
    spdlog::error("cannot open database {} for reading: {}", backend.Describe(),
                  std::string(opened_reader.status().message()));
    return false;
  }
  *writer = std::move(*opened_writer);
  *reader = std::move(*opened_reader);
  return true;
}

// Start-up's check of the database (MapStore::QuickCheck, SQLite's PRAGMA quick_check) may take
// this long; a larger file is served unchecked, said so (`hybridmap admin check` checks it all).
constexpr std::chrono::milliseconds kStartupCheckBudget{10'000};
// Lines of a failed check that are logged.
constexpr size_t kStartupCheckLines = 10;

// False (logged) when the start-up check finds the database damaged or cannot run.
bool CheckDatabase(storage::MapStore& writer, const storage::MapStoreBackend& backend) {
  const auto start = std::chrono::steady_clock::now();
  absl::StatusOr<std::string> result = writer.QuickCheck(kStartupCheckBudget);
  const auto took = std::chrono::duration_cast<std::chrono::milliseconds>(
      std::chrono::steady_clock::now() - start);
  if (absl::IsDeadlineExceeded(result.status())) {
    spdlog::warn("database {} not checked at start-up: {}; `hybridmap admin check` checks it",
                 backend.Describe(), std::string(result.status().message()));
    return true;
  }
  if (!result.ok()) {
    spdlog::error("cannot check database {}: {}", backend.Describe(),
                  std::string(result.status().message()));
    return false;
  }
  if (*result != "ok") {
    std::vector<std::string> lines = absl::StrSplit(*result, '\n');
    const size_t total = lines.size();
    if (lines.size() > kStartupCheckLines) lines.resize(kStartupCheckLines);
    spdlog::error(
        "database {} is damaged, not serving it; its quick check found {} problems:\n  {}{}\n"
        "Restore it from a backup (`hybridmap admin backup` makes them) or salvage what is left "
        "with `sqlite3 FILE .recover` (docs/storage.md)",
        backend.Describe(), total, absl::StrJoin(lines, "\n  "),
        total > lines.size() ? "\n  ..." : "");
    return false;
  }
  spdlog::info("database {} checked at start-up (quick check ok, {} ms)", backend.Describe(),
               took.count());
  return true;
}

// The query lane's settings; it yields while `context`'s writer is busy.
service::QueryServiceOptions QueryOptionsFor(
    const service::DaemonOptions& options, std::shared_ptr<const storage::MapStoreBackend> backend,
    engine::ServiceContext* context) {
  service::QueryServiceOptions query_options;
  query_options.store = std::move(backend);
  query_options.watch_poll_interval = std::chrono::milliseconds(options.watch_poll_ms);
  query_options.lane.threads = options.query_threads;
  query_options.lane.nice_increment = options.query_nice_increment;
  query_options.lane.writer_busy = [context] { return context->writer_activity.Busy(); };
  query_options.lane.inline_when_idle = options.query_inline_when_idle;
  query_options.lane.share_while_writing = options.query_share_while_writing;
  return query_options;
}

// The built-in model library into `context` (none without --models); false (logged) on an error.
bool LoadModels(const service::DaemonOptions& options, engine::ServiceContext* context) {
  context->models_dir = options.models_dir;
  if (options.models_dir.empty()) return true;
  auto builtin = engine::LoadBuiltinModels(options.models_dir);
  if (!builtin.ok()) {
    spdlog::error("cannot read the model library: {}", std::string(builtin.status().message()));
    return false;
  }
  context->builtin_models = std::move(*builtin);
  spdlog::info("model library {}: {} built-in models", options.models_dir,
               context->builtin_models.size());
  return true;
}

// The background hybrid pass, started: its own thread and connections, below registration's
// priority. Null when disabled, or when it cannot start (logged).
std::unique_ptr<engine::HybridScheduler> StartHybridPass(
    const service::DaemonOptions& options, std::shared_ptr<const storage::MapStoreBackend> backend,
    const engine::CommitListener& on_commit) {
  if (!options.hybrid_pass) return nullptr;
  engine::HybridSchedulerOptions hybrid_options;
  hybrid_options.store = std::move(backend);
  hybrid_options.models_dir = options.models_dir;
  hybrid_options.settle_ms = options.hybrid_settle_ms;
  hybrid_options.on_commit = on_commit;
  auto hybrid = std::make_unique<engine::HybridScheduler>(
      hybrid_options, engine::PaperHybridBuilder(mapping::HybridOptions{}));
  if (absl::Status s = hybrid->Start(); !s.ok()) {
    // Serving goes on without it: registration and queries do not depend on the pass.
    spdlog::error("hybrid pass disabled: {}", std::string(s.message()));
    hybrid.reset();
  }
  return hybrid;
}

// The gRPC server on options.listen with `services` behind `credentials`, reflection gated by
// `access`; sets *port to the bound port (0: none).
std::unique_ptr<grpc::Server> StartServer(const service::DaemonOptions& options,
                                          std::shared_ptr<grpc::ServerCredentials> credentials,
                                          const service::AccessControl* access,
                                          const std::vector<grpc::Service*>& services, int* port) {
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  // A port another server listens on is refused (gRPC sets SO_REUSEPORT by default, so a second
  // hybridmapd would share the port with the first and half the calls would reach each).
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  builder.AddListeningPort(options.listen, std::move(credentials), port);
  std::vector<std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>> gates;
  gates.push_back(std::make_unique<service::ReflectionGateFactory>(access));
  builder.experimental().SetInterceptorCreators(std::move(gates));
  builder.SetMaxReceiveMessageSize(static_cast<int>(engine::kMaxMessageBytes));
  builder.SetMaxSendMessageSize(static_cast<int>(engine::kMaxMessageBytes));
  builder.SetSyncServerOption(grpc::ServerBuilder::SyncServerOption::MAX_POLLERS,
                              options.grpc_max_pollers);
  for (grpc::Service* service : services) builder.RegisterService(service);
  return builder.BuildAndStart();
}

// Who may call (tokens from `store`, the admin token configured) and over which transport; false
// (logged) when the server must not start so.
bool SetUpSecurity(const service::DaemonOptions& options, storage::MapStore* store,
                   service::AccessOptions* access,
                   std::shared_ptr<grpc::ServerCredentials>* credentials) {
  absl::StatusOr<std::string> admin_token =
      service::ReadAdminToken(options, std::getenv(service::kAdminTokenEnvVar));
  if (!admin_token.ok()) {
    spdlog::error("{}", std::string(admin_token.status().message()));
    return false;
  }
  absl::StatusOr<std::vector<storage::AccessTokenRecord>> stored = store->ListAccessTokens();
  if (!stored.ok()) {
    spdlog::error("cannot read the access tokens: {}", std::string(stored.status().message()));
    return false;
  }
  // On once there is an admin token or any stored token: a database with tokens is never served
  // open because the admin token was left out of one start.
  access->enabled = !admin_token->empty() || !stored->empty();
  if (!admin_token->empty()) access->bootstrap_sha256 = service::Sha256(*admin_token);
  access->audit_keep_rows = static_cast<size_t>(options.audit_keep_rows);
  access->audit_refusals_per_second = options.audit_refusals_per_second;
  access->max_streams_per_token = options.max_streams_per_token;
  access->max_watchers_per_token = options.max_watchers_per_token;
  access->max_scans_per_second_per_token = options.max_scans_per_second_per_token;
  access->max_scan_burst_per_token = options.max_scan_burst_per_token;
  access->max_ingest_bytes_per_day_per_token = options.max_ingest_bytes_per_day_per_token;
  if (absl::Status s = service::CheckExposure(options, access->enabled); !s.ok()) {
    spdlog::error("{}", std::string(s.message()));
    return false;
  }
  absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> made =
      service::ServerCredentialsFor(options);
  if (!made.ok()) {
    spdlog::error("{}", std::string(made.status().message()));
    return false;
  }
  *credentials = std::move(*made);
  spdlog::info("authentication {}{}; transport {}", access->enabled ? "on" : "off",
               access->enabled ? "" : " (no admin token configured, loopback or --insecure)",
               options.tls_cert.empty()        ? "plaintext"
               : options.tls_client_ca.empty() ? "TLS"
                                               : "mutual TLS");
  return true;
}

// Who may call and over which transport (SetUpSecurity), with the store of tokens and the audit
// trail: a connection of its own, so that tokens are never read behind a scan's fsync.
struct Security {
  std::unique_ptr<storage::MapStore> store;
  std::unique_ptr<service::AccessControl> access;
  std::shared_ptr<grpc::ServerCredentials> credentials;
};

bool OpenSecurity(const service::DaemonOptions& options, const storage::MapStoreBackend& backend,
                  Security* security) {
  auto store = backend.OpenWriter();
  if (!store.ok()) {
    spdlog::error("cannot open database {}: {}", backend.Describe(),
                  std::string(store.status().message()));
    return false;
  }
  security->store = std::move(*store);
  service::AccessOptions access_options;
  if (!SetUpSecurity(options, security->store.get(), &access_options, &security->credentials)) {
    return false;
  }
  security->access = std::make_unique<service::AccessControl>(
      access_options.enabled ? security->store.get() : nullptr, access_options);
  return true;
}

// Serves until SIGTERM or SIGINT, then drains: no acknowledgement after the signal, in-flight
// calls get options.shutdown_grace_ms.
void ServeUntilSignal(const service::DaemonOptions& options, grpc::Server* server,
                      engine::ServiceContext* context) {
  // SIGTERM/SIGINT are blocked in every thread (set in main before any thread exists) and taken
  // here synchronously, so shutdown runs as ordinary code, not in a signal handler.
  std::thread signal_thread([&] {
    sigset_t set;
    sigemptyset(&set);
    sigaddset(&set, SIGTERM);
    sigaddset(&set, SIGINT);
    sigaddset(&set, SIGHUP);
    int sig = 0;
    // SIGHUP (a "reload") must not end the server: the TLS files are re-read by themselves.
    while (sigwait(&set, &sig) == 0 && sig == SIGHUP) {
      spdlog::info("SIGHUP: TLS certificate files are re-read every {} s; nothing else reloads",
                   service::kTlsRefreshIntervalS);
    }
    spdlog::info("signal {} received: draining, no acknowledgement after this point", sig);
    context->draining.store(true);
    server->Shutdown(std::chrono::system_clock::now() +
                     std::chrono::milliseconds(options.shutdown_grace_ms));
  });
  server->Wait();
  signal_thread.join();
}

int Run(const service::DaemonOptions& options) {
  if (absl::Status s = service::ApplyMallocOptions(options); !s.ok()) {
    spdlog::warn("{}; glibc's defaults stay", std::string(s.message()));
  }
  spdlog::set_level(spdlog::level::from_str(options.log_level));
  // One hybridmapd per database, before anything opens it.
  absl::StatusOr<std::shared_ptr<void>> lock = LockDatabase(options);
  if (!lock.ok()) {
    spdlog::error("{}", std::string(lock.status().message()));
    return kExitStartup;
  }
  std::unique_ptr<storage::MapStore> writer, reader;
  const std::shared_ptr<const storage::MapStoreBackend> backend = OpenBackend(options);
  if (!OpenStores(*backend, &writer, &reader) || !CheckDatabase(*writer, *backend)) {
    return kExitStartup;
  }

  Security security;
  if (!OpenSecurity(options, *backend, &security)) return kExitStartup;
  const service::AccessControl* access = security.access.get();

  engine::ServiceContext context;
  context.writer = writer.get();
  context.reader = reader.get();
  context.limits = options.limits;
  // The query service first: its watch hub is told of every commit by the committers below, so
  // it outlives them.
  service::QueryServiceOptions query_options = QueryOptionsFor(options, backend, &context);
  query_options.access = access;
  auto query = service::QueryService::Create(&context, query_options);
  if (!query.ok()) {
    spdlog::error("cannot open database {} for queries: {}", backend->Describe(),
                  std::string(query.status().message()));
    return kExitStartup;
  }
  engine::WatchHub* hub = &(*query)->watch_hub();
  // A deleted map (Admin.DeleteMap): what the query side keeps of it goes.
  service::QueryService* queries = query->get();
  context.maps.OnDeleted([queries](const std::string& map) { queries->ForgetMap(map); });
  const engine::CommitListener on_commit = [hub](const std::string& map, core::Version version) {
    hub->Notify(map, version);
  };

  engine::MapWorkerOptions worker_options;
  worker_options.store = backend;
  worker_options.on_commit = on_commit;
  worker_options.clear_free_space = options.clear_free_space;
  worker_options.max_batch_scans = static_cast<size_t>(options.max_batch_scans);
  engine::MapWorkerPool workers(worker_options);
  if (absl::Status s = workers.Recover(*reader); !s.ok()) {
    spdlog::error("cannot resume registration: {}", std::string(s.message()));
    return kExitStartup;
  }
  context.workers = &workers;
  if (!LoadModels(options, &context)) return kExitStartup;
  std::unique_ptr<engine::HybridScheduler> hybrid = StartHybridPass(options, backend, on_commit);
  service::IngestService ingest(&context, access);
  service::AdminService admin(&context, access, BackupDir(options));
  service::AccessService access_service(access);
  int port = 0;
  std::unique_ptr<grpc::Server> server =
      StartServer(options, std::move(security.credentials), access,
                  {&ingest, &admin, query->get(), &access_service}, &port);
  if (!server || port == 0) {
    spdlog::error("cannot listen on {}", options.listen);
    return kExitStartup;
  }
  spdlog::info("hybridmapd listening on port {} ({}), database {}", port, options.listen,
               backend->Describe());
  if (!options.port_file.empty() && !WritePortFile(options.port_file, port)) {
    spdlog::error("cannot write port file {}", options.port_file);
    server->Shutdown();
    return kExitStartup;
  }
  ServeUntilSignal(options, server.get(), &context);
  workers.Stop();  // finishes each map's batch in progress; queued scans stay pending on disk
  if (hybrid) hybrid->Stop();  // finishes the pass in progress; the next start resumes
  spdlog::info("hybridmapd stopped; every acknowledged scan is committed");
  return kExitOk;
}

// SIGTERM, SIGINT and SIGHUP blocked in the calling thread and every thread it starts afterwards;
// the server takes them with sigwait (ServeUntilSignal).
void BlockShutdownSignals() {
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGTERM);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGHUP);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);
}

// The command line; a flag given overrides the config file (not given: empty, or -1).
struct Flags {
  std::string config;
  std::string listen, db, store, port_file, log_level, durability, models_dir, hybrid_pass;
  std::string clear_free_space;
  int hybrid_settle_ms = -1;
  int max_batch_scans = -1;
  int watch_poll_ms = -1;
  int query_threads = -1, query_nice_increment = -1;
  std::string query_inline_when_idle;
  double query_share_while_writing = -1;
  int grpc_max_pollers = -1;
  int malloc_trim_threshold_mb = -1;
  std::string admin_token_file, tls_cert, tls_key, tls_client_ca, backup_dir;
  bool insecure = false;
  // Given or not: a negative value reaches ValidateDaemonOptions (a clear error), not a default.
  std::optional<double> max_scans_per_second_per_token;
  std::optional<int> max_scan_burst_per_token;
  std::optional<int64_t> max_ingest_bytes_per_day_per_token;
};

void AddFlags(CLI::App& app, Flags* f) {
  app.add_option("--config", f->config, "YAML config file (unknown keys are an error)")
      ->check(CLI::ExistingFile);
  app.add_option("--listen", f->listen, "address to listen on, host:port (port 0: any free port)");
  app.add_option("--db", f->db, "SQLite database file (created when absent; the default store)");
  app.add_option("--store", f->store,
                 "PostgreSQL instead of SQLite: postgres://user@host:port/database (libpq URI; "
                 "exclusive with --db)");
  app.add_option("--port-file", f->port_file, "write the bound port to this file once listening");
  app.add_option("--log-level", f->log_level, "trace|debug|info|warn|error");
  app.add_option("--durability", f->durability,
                 "full (survive power loss) | normal (survive crash)");
  app.add_option("--models", f->models_dir,
                 "built-in model library (a models/ dir with library.json; default: the one of the "
                 "build tree or the install, see core/data_dirs.h; none: only uploaded models)");
  app.add_option("--clear-free-space", f->clear_free_space,
                 "on|off: points later scans see through leave the map (moving things)")
      ->check(CLI::IsMember({"on", "off"}));
  app.add_option("--hybrid-pass", f->hybrid_pass, "on|off: the background hybrid pass")
      ->check(CLI::IsMember({"on", "off"}));
  app.add_option("--max-batch-scans", f->max_batch_scans,
                 "scans registered per committed version at most (1: one version per scan)");
  app.add_option("--hybrid-settle-ms", f->hybrid_settle_ms,
                 "wait this long after a registration commit before a hybrid pass");
  app.add_option("--watch-poll-ms", f->watch_poll_ms,
                 "how often watchers poll for commits made by another process");
  app.add_option("--query-threads", f->query_threads,
                 "query RPCs run on this many threads below ingest's priority (0: on gRPC's)");
  app.add_option("--query-nice-increment", f->query_nice_increment,
                 "how far below the daemon's CPU priority the query threads run (nice, 0..19)");
  app.add_option("--query-inline-when-idle", f->query_inline_when_idle,
                 "on|off: tile streams run on gRPC's threads while no scan arrives")
      ->check(CLI::IsMember({"on", "off"}));
  app.add_option("--query-share-while-writing", f->query_share_while_writing,
                 "while scans arrive, query threads use at most this share of a core (1: no cap)");
  app.add_option("--grpc-max-pollers", f->grpc_max_pollers,
                 "gRPC sync-server threads kept polling between calls (more exit, 1..1024)");
  app.add_option("--malloc-trim-threshold-mb", f->malloc_trim_threshold_mb,
                 "return free heap memory to the kernel only above this many MiB (0: glibc's)");
  app.add_option(
      "--admin-token-file", f->admin_token_file,
      "the first admin token (else $HYBRIDMAP_ADMIN_TOKEN); with one, calls need tokens");
  app.add_option("--tls-cert", f->tls_cert, "PEM certificate chain of the server: TLS");
  app.add_option("--tls-key", f->tls_key, "PEM private key of --tls-cert");
  app.add_option("--tls-client-ca", f->tls_client_ca,
                 "PEM CA bundle: clients must present a certificate it signed (mutual TLS)");
  app.add_option("--backup-dir", f->backup_dir,
                 "where Admin.Backup writes its copies (default: <db>.backups)");
  app.add_flag("--insecure", f->insecure,
               "allow listening beyond loopback without TLS or without tokens");
  app.add_option("--max-scans-per-second-per-token", f->max_scans_per_second_per_token,
                 "scans one token may upload per second (0: no limit, the default); over it "
                 "RESOURCE_EXHAUSTED with the wait");
  app.add_option("--max-scan-burst-per-token", f->max_scan_burst_per_token,
                 "scans one token may upload at once within that rate (0: one second's worth)");
  app.add_option("--max-ingest-bytes-per-day-per-token", f->max_ingest_bytes_per_day_per_token,
                 "scan payload bytes one token may upload in 24 h (0: no limit, the default; a "
                 "restart resets the count)");
}

// The flags given, over `options` (the config file's, or the defaults).
void ApplyFlags(const Flags& f, service::DaemonOptions* options) {
  if (!f.listen.empty()) options->listen = f.listen;
  if (!f.db.empty()) {
    options->db = f.db;
    options->db_given = true;
  }
  if (!f.store.empty()) options->store = f.store;
  if (!f.port_file.empty()) options->port_file = f.port_file;
  if (!f.log_level.empty()) options->log_level = f.log_level;
  if (!f.durability.empty()) options->durability = f.durability;
  if (!f.models_dir.empty()) options->models_dir = f.models_dir;
  if (!f.hybrid_pass.empty()) options->hybrid_pass = f.hybrid_pass == "on";
  if (!f.clear_free_space.empty()) options->clear_free_space = f.clear_free_space == "on";
  if (f.hybrid_settle_ms >= 0) options->hybrid_settle_ms = f.hybrid_settle_ms;
  if (f.max_batch_scans >= 0) options->max_batch_scans = f.max_batch_scans;
  if (f.watch_poll_ms >= 0) options->watch_poll_ms = f.watch_poll_ms;
  if (f.query_threads >= 0) options->query_threads = f.query_threads;
  if (f.query_nice_increment >= 0) options->query_nice_increment = f.query_nice_increment;
  if (!f.query_inline_when_idle.empty()) {
    options->query_inline_when_idle = f.query_inline_when_idle == "on";
  }
  if (f.query_share_while_writing >= 0) {
    options->query_share_while_writing = f.query_share_while_writing;
  }
  if (f.grpc_max_pollers >= 0) options->grpc_max_pollers = f.grpc_max_pollers;
  if (f.malloc_trim_threshold_mb >= 0) {
    options->malloc_trim_threshold_mb = f.malloc_trim_threshold_mb;
  }
  if (!f.admin_token_file.empty()) options->admin_token_file = f.admin_token_file;
  if (!f.tls_cert.empty()) options->tls_cert = f.tls_cert;
  if (!f.tls_key.empty()) options->tls_key = f.tls_key;
  if (!f.tls_client_ca.empty()) options->tls_client_ca = f.tls_client_ca;
  if (f.insecure) options->insecure = true;
  if (!f.backup_dir.empty()) options->backup_dir = f.backup_dir;
  if (f.max_scans_per_second_per_token) {
    options->max_scans_per_second_per_token = *f.max_scans_per_second_per_token;
  }
  if (f.max_scan_burst_per_token) options->max_scan_burst_per_token = *f.max_scan_burst_per_token;
  if (f.max_ingest_bytes_per_day_per_token) {
    options->max_ingest_bytes_per_day_per_token = *f.max_ingest_bytes_per_day_per_token;
  }
}

// models_dir "none": no built-in library; empty: the one found (core/data_dirs.h), if any.
void ResolveModelsDir(service::DaemonOptions* options) {
  if (options->models_dir == kNoModels) {
    options->models_dir.clear();
  } else if (options->models_dir.empty()) {
    options->models_dir = core::FindModelsDir();
  }
}

}  // namespace
}  // namespace hybridmap

int main(int argc, char** argv) {
  // Debian builds Abseil with the Mutex deadlock detector on: it records every lock acquisition in
  // a global graph (measured ~4x the cost of an uncontended lock), and gRPC takes absl::Mutex
  // locks many times per call. The daemon's lock order is reviewed, not discovered at run time.
  absl::SetMutexDeadlockDetectionMode(absl::OnDeadlockCycle::kIgnore);
  hybridmap::BlockShutdownSignals();

  hybridmap::service::DaemonOptions options;
  CLI::App app{"hybridmapd: the hybridmap mapping server"};
  hybridmap::Flags flags;
  hybridmap::AddFlags(app, &flags);
  CLI11_PARSE(app, argc, argv);

  if (!flags.config.empty()) {
    auto loaded = hybridmap::service::LoadDaemonConfig(flags.config, options);
    if (!loaded.ok()) {
      std::fprintf(stderr, "hybridmapd: %s\n", std::string(loaded.status().message()).c_str());
      return hybridmap::kExitUsage;
    }
    options = *loaded;
  }
  hybridmap::ApplyFlags(flags, &options);
  hybridmap::ResolveModelsDir(&options);
  if (absl::Status s = hybridmap::service::ValidateDaemonOptions(options); !s.ok()) {
    std::fprintf(stderr, "hybridmapd: %s\n", std::string(s.message()).c_str());
    return hybridmap::kExitUsage;
  }
  return hybridmap::Run(options);
}
