// Query throughput and latency of the real hybridmapd on realistic tiles (Draco, 50–100 KB),
// beside two baselines measured in the same run: the raw loopback TCP rate (one socket, 64 KiB
// writes) and the bare SQLite read rate (SELECT payload by id on the same file). Also ingest
// throughput (scans stored per second) alone and under a read load.
//
//   query_bench [--seconds S] [--repeats N] [--tiles T] [--ingest-scans N] [--rates R1,R2,...]
//               [--server-bin HYBRIDMAPD] [--server-args "FLAGS"] [--ab-args "FLAGS"]
//               [--ab-bin HYBRIDMAPD] [--ab-secure|--ab-auth]
//               [--region-tiles N] [--client-window BYTES] [--client-frame BYTES]
//               [--client-no-bdp] [--no-ingest] [--ingest-only] [--rows 1,8,64,64x16]
//               [--no-open] [--reader-process] [--smoke] [--clients 1,8,64] [--json FILE]
//
// --clients: the client counts of the closed-loop rows of one tile per call (default 1,8,64).
// --json FILE: the closed-loop figures per repeat (daemon A beside B, beside loopback TCP), the
// latency per client count and the ingest figures (bench/bench_json.h), for
// tools/bench_report.py; the text output stays as it is.
// --ab-secure: daemon B serves TLS with an admin token and its readers use both (the cost of
// auth + TLS beside plaintext A); --ab-auth: the token alone over plaintext (auth's share). Both
// with --no-ingest (the uploader would connect without them).
// --server-args: extra hybridmapd flags (both daemons). --ab-args / --ab-bin: every phase also runs
// against a second daemon B started with these extra flags (e.g. "--query-threads 0") and/or from
// another build's binary (a before/after of a change), interleaved repeat by repeat with A; rows
// are then labelled "A" and "B".
// --ingest-scans: scans uploaded per ingest measurement (default 24; more: less noise).
// --reader-process: the ingest phases' readers run in a child process (their own gRPC runtime).
// --region-tiles: tiles per call of the region rows (the operator pattern, default 16).
// --client-window, --client-frame, --client-no-bdp: the load generator's HTTP/2 stream receive
// window, largest frame it accepts, and no BDP probing (client-side settings: they decide how the
// server frames and paces its answers).
// --rows: only these closed-loop rows ("C": C clients, one tile per call; "CxN": N tiles per
// call); --no-open: no open-loop rows (both for profiling one row, e.g. perf -p <server pid>).
//
// Two load models, both GetTiles of one random tile per request, each client on its own TCP
// connection, driven by the gRPC callback API (no thread per client, so the client side costs the
// shared cores as little as possible; the client parses every message but does not re-hash the
// payload the way client::Client does):
//  - closed loop (saturation): 1, 8 and 64 clients, each sending its next request as soon as the
//    previous answer is complete. By Little's law the mean latency is clients / throughput, so at
//    64 clients it measures the queue, not the service time.
//  - open loop (a fleet): 64 clients, each sending at a fixed mean rate (Poisson arrivals,
//    independent of the answers); latency is measured from the SCHEDULED send time, so a server
//    that falls behind is charged for the wait (no coordinated omission). Reported per offered
//    aggregate rate, with the highest rate whose p99 is <= 5 ms.
//
// Figures are medians over the repeats (ranges printed beside them); the ingest phases pair each
// loaded figure with an alone one measured right before it and also print the kept share per pair.
// Nothing is asserted: this is a benchmark (--smoke runs every step briefly so that ctest keeps it
// working).
#include <arpa/inet.h>
#include <grpcpp/create_channel.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/security/credentials.h>
#include <netinet/in.h>
#include <spawn.h>
#include <sqlite3.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <mutex>
#include <queue>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "absl/synchronization/mutex.h"
#include "bench/bench_json.h"
#include "client/access_client.h"
#include "client/client.h"
#include "client/connection.h"
#include "client/scan_uploader.h"
#include "core/draco_codec.h"
#include "core/stats.h"
#include "hybridmap/v1/query.grpc.pb.h"
#include "proto/wire.h"
#include "storage/sqlite/sqlite_map_store.h"
#include "tests/testing/server_process.h"

namespace hybridmap {
namespace {

using Clock = std::chrono::steady_clock;

constexpr int kOpenLoopClients = 64;
constexpr double kP99TargetMs = 5.0;
constexpr char kLaneThreads[] = "hm-query-lane";  // the daemon's query lane threads' name

struct Options {
  double seconds = 3.0;
  int repeats = 3;
  int tiles = 64;
  int ingest_scans = 24;  // per ingest measurement (--ingest-scans)
  // Offered aggregate rates (tiles/s) of the open-loop model.
  std::vector<double> rates = {250, 500, 1000, 1500, 2000, 3000};
  bool smoke = false;
  bool ingest = true;
  bool queries = true;  // false (--ingest-only): only the ingest phases, the fleet at rates[0]
  std::string server_bin = HYBRIDMAPD_PATH;  // another build's daemon, for before/after figures
  std::vector<std::string> server_args;      // extra hybridmapd flags
  // When set: the ingest phases also run against a second daemon (same binary, its own copy of
  // the database) started with these flags instead, alternating with the first, for A/B figures
  // of a daemon option in the same run.
  std::vector<std::string> ab_args;
  std::string ab_bin;  // --ab-bin: daemon B is this binary (another build) instead
  bool ab = false;
  // --ab-secure: daemon B serves TLS with an admin token (a CA, certificate and token made here
  // with openssl); its readers connect over TLS and send the token: the cost of auth + TLS.
  bool ab_secure = false;
  bool ab_tls = true;     // --ab-auth: the token alone, over plaintext (auth's share of the cost)
  int region_tiles = 16;  // tiles per GetTiles call of the "region" rows
  // --rows: only these closed-loop rows ("64" one tile per call, "64x16" regions); empty: all.
  std::vector<std::string> rows;
  bool open_loop = true;  // false (--no-open): skip the open-loop rows
  // --reader-process: during the ingest phases the readers run in a child process (this binary
  // again, --reader-child), so that they do not share this process's gRPC runtime (its polling
  // threads) with the uploader; they still share the machine's two cores.
  bool reader_process = false;
  std::vector<int> clients = {1, 8, 64};  // --clients: the closed-loop rows of one tile per call
  std::string json_path;                  // --json
  int argc = 0;                           // the command line, for the JSON's "command"
  char** argv = nullptr;
};

std::string g_self_exe;  // this binary, for --reader-process

using core::Median;
using core::Percentile;

double SecondsSince(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

// "median (min-max)" of a figure over the repeats, with `decimals` decimals.
std::string Spread(const std::vector<double>& v, int decimals) {
  if (v.empty()) return "-";
  const auto [lo, hi] = std::minmax_element(v.begin(), v.end());
  if (v.size() == 1) return absl::StrFormat("%.*f", decimals, v.front());
  return absl::StrFormat("%.*f (%.*f-%.*f)", decimals, Median(v), decimals, *lo, decimals, *hi);
}

// A tile as the worker writes it: wall and floor surfaces of an 8 m cube, 16-bit Draco.
core::PointCloud TileCloud(int seed, int points) {
  std::mt19937 rng(static_cast<uint32_t>(seed));
  std::uniform_real_distribution<float> u(0.0f, 8.0f);
  std::normal_distribution<float> noise(0.0f, 0.004f);
  core::PointCloud cloud;
  for (int i = 0; i < points; ++i) {
    const float a = u(rng), b = u(rng);
    if (i % 3 == 0)
      cloud.points.emplace_back(a, b, noise(rng));
    else if (i % 3 == 1)
      cloud.points.emplace_back(a, 0.5f + noise(rng), b * 0.4f);
    else
      cloud.points.emplace_back(7.5f + noise(rng), a, b * 0.4f);
  }
  return cloud;
}

// Writes `count` tiles of 50–100 KB into map "bench" (one version); returns the mean tile bytes.
double PrepareTiles(const std::string& db, int count) {
  storage::SqliteOptions so;
  so.path = db;
  so.synchronous_full = false;
  auto store = storage::SqliteMapStore::Open(so);
  if (!store.ok()) std::abort();
  if (!(*store)->CreateMap("bench", "query bench").ok()) std::abort();
  core::DracoEncodeOptions eo;
  eo.quantization_bits = 16;
  storage::VersionCommit commit;
  commit.map_name = "bench";
  commit.cause = "bench tiles";
  double bytes = 0;
  for (int i = 0; i < count; ++i) {
    auto encoded = core::EncodeDraco(TileCloud(i, 22000), eo);
    if (!encoded.ok()) std::abort();
    storage::TileWrite tile;
    tile.key.ix = i % 8;
    tile.key.iy = i / 8;
    storage::TilePart part;
    part.codec = encoded->codec;
    part.codec_version = encoded->codec_version;
    part.point_count = encoded->point_count;
    part.payload = std::move(encoded->bytes);
    bytes += static_cast<double>(part.payload.size());
    tile.parts.push_back(std::move(part));
    commit.put_tiles.push_back(std::move(tile));
  }
  if (!(*store)->CommitVersion(commit).ok()) std::abort();
  return bytes / count;
}

// --- baselines ----------------------------------------------------------------------------------

// MB/s of one loopback TCP stream, 64 KiB writes.
double LoopbackMBps(size_t total_bytes) {
  const int listener = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof(addr);
  if (bind(listener, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 ||
      listen(listener, 1) != 0 || getsockname(listener, reinterpret_cast<sockaddr*>(&addr), &len)) {
    std::abort();
  }
  std::thread sink([listener] {
    const int c = accept(listener, nullptr, nullptr);
    std::vector<char> buf(1 << 16);
    while (read(c, buf.data(), buf.size()) > 0) {
    }
    close(c);
  });
  const int s = socket(AF_INET, SOCK_STREAM, 0);
  if (connect(s, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0) std::abort();
  std::vector<char> buf(1 << 16, 'x');
  const auto start = Clock::now();
  size_t sent = 0;
  while (sent < total_bytes) {
    const ssize_t n = write(s, buf.data(), buf.size());
    if (n <= 0) std::abort();
    sent += static_cast<size_t>(n);
  }
  shutdown(s, SHUT_WR);
  close(s);
  sink.join();
  const double secs = SecondsSince(start);
  close(listener);
  return static_cast<double>(sent) / secs / 1e6;
}

struct Rate {
  double offered_per_s = 0;  // open loop only
  double tiles_per_s = 0;
  double mb_per_s = 0;
  double p50_ms = 0;
  double p99_ms = 0;
  int errors = 0;
  // CPU time (user + system) per answered tile: of the server process and of this process (the
  // clients). Unlike the rates, these hardly depend on how busy the shared machine is.
  double server_cpu_us = 0;
  double client_cpu_us = 0;
  double lane_share = 0;  // of the server's CPU time, the share its query lane's threads used
};

// CPU seconds (user + system) used so far by a process or thread (`path`: /proc/<pid>/stat or
// /proc/<pid>/task/<tid>/stat; fields 14 and 15).
double StatCpuSeconds(const std::string& path) {
  std::ifstream in(path);
  std::string stat;
  std::getline(in, stat);
  const size_t end_of_name = stat.rfind(')');
  if (end_of_name == std::string::npos) return 0.0;
  std::vector<std::string> fields = absl::StrSplit(stat.substr(end_of_name + 2), ' ');
  if (fields.size() < 13) return 0.0;
  // fields[0] is field 3 (state): utime is field 14, stime field 15.
  return (std::atof(fields[11].c_str()) + std::atof(fields[12].c_str())) /
         static_cast<double>(sysconf(_SC_CLK_TCK));
}

double ProcessCpuSeconds(pid_t pid) {
  return StatCpuSeconds("/proc/" + std::to_string(pid) + "/stat");
}

// CPU seconds of the threads of `pid` named `name` (the daemon's query lane: "hm-query-lane").
double ThreadsCpuSeconds(pid_t pid, const std::string& name) {
  const std::string dir = "/proc/" + std::to_string(pid) + "/task";
  double total = 0;
  std::error_code ec;
  for (const auto& task : std::filesystem::directory_iterator(dir, ec)) {
    std::ifstream comm(task.path() / "comm");
    std::string thread_name;
    std::getline(comm, thread_name);
    if (thread_name == name) total += StatCpuSeconds(task.path() / "stat");
  }
  return total;
}

double SelfCpuSeconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

// Bare SQLite: SELECT payload by row id on the same file, one connection.
Rate SqliteRate(const std::string& db, double seconds) {
  sqlite3* con = nullptr;
  sqlite3_open_v2(db.c_str(), &con, SQLITE_OPEN_READONLY, nullptr);
  sqlite3_stmt* ids = nullptr;
  sqlite3_prepare_v2(con, "SELECT id FROM tiles", -1, &ids, nullptr);
  std::vector<int64_t> rows;
  while (sqlite3_step(ids) == SQLITE_ROW) rows.push_back(sqlite3_column_int64(ids, 0));
  sqlite3_finalize(ids);
  sqlite3_stmt* get = nullptr;
  sqlite3_prepare_v2(con, "SELECT payload FROM tiles WHERE id = ?", -1, &get, nullptr);
  std::mt19937 rng(1);
  std::vector<double> lat;
  double bytes = 0;
  const auto start = Clock::now();
  while (SecondsSince(start) < seconds) {
    const auto t = Clock::now();
    sqlite3_bind_int64(get, 1, rows[rng() % rows.size()]);
    if (sqlite3_step(get) != SQLITE_ROW) std::abort();
    bytes += sqlite3_column_bytes(get, 0);
    sqlite3_reset(get);
    lat.push_back(SecondsSince(t) * 1e3);
  }
  const double secs = SecondsSince(start);
  sqlite3_finalize(get);
  sqlite3_close(con);
  return {0.0,
          static_cast<double>(lat.size()) / secs,
          bytes / secs / 1e6,
          Percentile(lat, 0.5),
          Percentile(lat, 0.99),
          0};
}

// --- the load generator -------------------------------------------------------------------------

// The readers' HTTP/2 stream receive window (--client-window; 0: gRPC's default, 64 KiB grown by
// BDP probing). Below one tile, each answer waits for a WINDOW_UPDATE round trip.
int g_client_window = 0;
// The largest HTTP/2 frame the readers accept (--client-frame; 0: gRPC's default, 16 KiB): the
// server cuts each answer into DATA frames of at most this size.
int g_client_frame = 0;
bool g_client_bdp = true;  // --client-no-bdp: no BDP probing (pings) by the readers

// Daemons served over TLS with a token (--ab-secure): address → the CA's PEM and the token.
struct Secured {
  std::string ca_pem;
  std::string ca_path;
  std::string token;
};

// An operator token for the readers of the secured daemon at `address`, made with its admin
// token: the readers then go the way a fleet's do (a stored token, not the configured one).
bool UseOperatorToken(const std::string& address, Secured* secured) {
  client::ConnectionOptions admin;
  admin.token = secured->token;
  admin.tls_ca = secured->ca_path;
  auto channel = client::CreateChannel(address, admin);
  if (!channel.ok()) return false;
  auto made = client::AccessClient(*channel).CreateToken({"operator", "", {}, 0});
  if (!made.ok()) {
    std::fprintf(stderr, "query_bench: no operator token: %s\n", made.status().ToString().c_str());
    return false;
  }
  secured->token = made->token;
  return true;
}
std::map<std::string, Secured> g_secured;

// The token a reader of `address` sends ("" none).
const std::string& TokenOf(const std::string& address) {
  static const std::string kNone;
  auto it = g_secured.find(address);
  return it == g_secured.end() ? kNone : it->second.token;
}

std::shared_ptr<grpc::Channel> OwnChannel(const std::string& address) {
  grpc::ChannelArguments args;
  args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);  // one TCP connection per client
  if (g_client_window > 0) args.SetInt(GRPC_ARG_HTTP2_STREAM_LOOKAHEAD_BYTES, g_client_window);
  if (g_client_frame > 0) args.SetInt(GRPC_ARG_HTTP2_MAX_FRAME_SIZE, g_client_frame);
  if (!g_client_bdp) args.SetInt(GRPC_ARG_HTTP2_BDP_PROBE, 0);
  args.SetMaxReceiveMessageSize(8 << 20);
  auto secured = g_secured.find(address);
  if (secured != g_secured.end() && !secured->second.ca_pem.empty()) {
    grpc::SslCredentialsOptions tls;
    tls.pem_root_certs = secured->second.ca_pem;
    return grpc::CreateCustomChannel(address, grpc::SslCredentials(tls), args);
  }
  return grpc::CreateCustomChannel(address, grpc::InsecureChannelCredentials(), args);
}

// Requests GetTiles of random tiles from `clients` connections and records the latency of each
// answer from its scheduled send time. Thread-safe: callbacks run on gRPC's threads.
class Load {
 public:
  // `server_pid`: the server process whose CPU time is measured (-1: none).
  // `tiles_per_call`: distinct random tiles per GetTiles call (1: one tile per call).
  Load(const std::string& address, pid_t server_pid, const std::vector<core::TileKey>& keys,
       int clients, int tiles_per_call = 1)
      : keys_(keys),
        server_pid_(server_pid),
        tiles_per_call_(std::min<int>(tiles_per_call, static_cast<int>(keys.size()))),
        authorization_(TokenOf(address).empty() ? "" : "Bearer " + TokenOf(address)) {
    for (int c = 0; c < clients; ++c) {
      stubs_.push_back(v1::Query::NewStub(OwnChannel(address)));
      rngs_.emplace_back(static_cast<uint32_t>(c + 7));
    }
    // Connect every channel before measuring.
    for (auto& stub : stubs_) {
      grpc::ClientContext context;
      if (!authorization_.empty()) context.AddMetadata("authorization", authorization_);
      v1::ListTilesRequest request;
      request.set_map_id("bench");
      v1::ListTilesResponse response;
      context.set_wait_for_ready(true);
      context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
      stub->ListTiles(&context, request, &response);
    }
  }

  // Closed loop: every client keeps one request in flight until `seconds` pass or *stop is set.
  Rate Closed(double seconds, const std::atomic<bool>* stop = nullptr) {
    Reset();
    closed_ = true;
    end_ = start_ +
           std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
    stop_ = stop;
    for (int c = 0; c < static_cast<int>(stubs_.size()); ++c) Send(c, Clock::now());
    return Wait(seconds);
  }

  // Open loop: Poisson arrivals at `aggregate_per_s` spread evenly over the clients.
  Rate Open(double aggregate_per_s, double seconds) {
    Reset();
    closed_ = false;
    stop_ = nullptr;
    const double per_client = aggregate_per_s / static_cast<double>(stubs_.size());
    using Slot = std::pair<Clock::time_point, int>;
    std::priority_queue<Slot, std::vector<Slot>, std::greater<Slot>> next;
    std::mt19937 rng(99);
    std::exponential_distribution<double> gap(per_client);
    auto after = [&](Clock::time_point t) {
      return t +
             std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(gap(rng)));
    };
    for (int c = 0; c < static_cast<int>(stubs_.size()); ++c) next.push({after(start_), c});
    const auto end = start_ + std::chrono::duration_cast<Clock::duration>(
                                  std::chrono::duration<double>(seconds));
    int sent = 0;
    while (true) {
      const auto [at, c] = next.top();
      if (at >= end) break;
      next.pop();
      std::this_thread::sleep_until(at);
      Send(c, at);  // latency counts from `at`, however late this thread got here
      ++sent;
      next.push({after(at), c});
    }
    Rate r = Wait(seconds);
    r.offered_per_s = static_cast<double>(sent) / seconds;
    return r;
  }

 private:
  class Call : public grpc::ClientReadReactor<v1::TilePart> {
   public:
    Call(Load* load, int client, Clock::time_point scheduled)
        : load_(load), client_(client), scheduled_(scheduled) {}
    void Start(v1::Query::Stub* stub, const std::vector<core::TileKey>& keys) {
      request_.set_map_id("bench");
      for (const core::TileKey& key : keys) wire::ToProto(key, request_.add_keys());
      context_.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
      if (!load_->authorization_.empty()) {
        context_.AddMetadata("authorization", load_->authorization_);
      }
      stub->async()->GetTiles(&context_, &request_, this);
      StartRead(&part_);
      StartCall();
    }
    void OnReadDone(bool ok) override {
      if (!ok) return;
      bytes_ += part_.data().size();
      ++parts_;
      StartRead(&part_);
    }
    void OnDone(const grpc::Status& status) override {
      // The call is gone before the load hears of it: once the last one reports, the load (and
      // its channels) may be destroyed.
      Load* const load = load_;
      const int client = client_;
      const Clock::time_point scheduled = scheduled_;
      const double bytes = bytes_;
      const int parts = parts_;
      const bool ok = status.ok();
      delete this;
      load->Finished(client, scheduled, bytes, parts, ok);
    }

   private:
    Load* const load_;
    const int client_;
    const Clock::time_point scheduled_;
    grpc::ClientContext context_;
    v1::GetTilesRequest request_;
    v1::TilePart part_;
    double bytes_ = 0;
    int parts_ = 0;
  };

  void Reset() {
    std::lock_guard<std::mutex> lock(mu_);
    latencies_.clear();
    tiles_ = 0;
    bytes_ = 0;
    errors_ = 0;
    in_flight_ = 0;
    start_ = Clock::now();
    server_cpu_start_ = server_pid_ > 0 ? ProcessCpuSeconds(server_pid_) : 0.0;
    lane_cpu_start_ = server_pid_ > 0 ? ThreadsCpuSeconds(server_pid_, kLaneThreads) : 0.0;
    client_cpu_start_ = SelfCpuSeconds();
  }

  // Starts a request of `client`; `counted`: its slot in in_flight_ is taken already (a closed
  // loop's next request replaces the one that just finished).
  void Send(int client, Clock::time_point scheduled, bool counted = false) {
    std::vector<core::TileKey> keys;
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (!counted) ++in_flight_;
      std::mt19937& rng = rngs_[static_cast<size_t>(client)];
      const size_t first = rng() % keys_.size();
      // Distinct tiles: consecutive indices from a random start (a region of the map).
      for (int i = 0; i < tiles_per_call_; ++i) keys.push_back(keys_[(first + i) % keys_.size()]);
    }
    auto* call = new Call(this, client, scheduled);
    call->Start(stubs_[static_cast<size_t>(client)].get(), keys);
  }

  void Finished(int client, Clock::time_point scheduled, double bytes, int parts, bool ok) {
    const auto now = Clock::now();
    bool again = false;
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (ok) {
        latencies_.push_back(std::chrono::duration<double, std::milli>(now - scheduled).count());
        tiles_ += parts;
        bytes_ += bytes;
        last_done_ = now;
      } else {
        ++errors_;
      }
      again = closed_ && now < end_ && (stop_ == nullptr || !stop_->load());
      if (!again) {
        --in_flight_;
        done_.notify_all();  // under the lock: Wait() may destroy the load right after
        return;
      }
    }
    Send(client, now, /*counted=*/true);
  }

  // Waits for every request in flight, then summarises.
  Rate Wait(double seconds) {
    std::unique_lock<std::mutex> lock(mu_);
    done_.wait(lock, [&] { return in_flight_ == 0; });
    const double active = std::chrono::duration<double>(last_done_ - start_).count();
    // A load stopped from outside (*stop_) ran for as long as it answered.
    const double secs = stop_ != nullptr ? std::max(active, 1e-3) : std::max(seconds * 0.5, active);
    Rate r;
    r.tiles_per_s = static_cast<double>(tiles_) / secs;
    r.mb_per_s = bytes_ / secs / 1e6;
    r.p50_ms = Percentile(latencies_, 0.5);
    r.p99_ms = Percentile(latencies_, 0.99);
    r.errors = errors_;
    const double tiles = std::max<double>(1.0, static_cast<double>(tiles_));
    if (server_pid_ > 0) {
      const double server_cpu = ProcessCpuSeconds(server_pid_) - server_cpu_start_;
      r.server_cpu_us = server_cpu * 1e6 / tiles;
      r.lane_share =
          server_cpu > 0
              ? (ThreadsCpuSeconds(server_pid_, kLaneThreads) - lane_cpu_start_) / server_cpu
              : 0.0;
    }
    r.client_cpu_us = (SelfCpuSeconds() - client_cpu_start_) * 1e6 / tiles;
    if (errors_ > 0) std::cerr << "query_bench: " << errors_ << " failed calls\n";
    return r;
  }

  const std::vector<core::TileKey> keys_;
  const pid_t server_pid_;
  const int tiles_per_call_;
  const std::string authorization_;  // "Bearer <token>" for a secured daemon; "" none
  double server_cpu_start_ = 0, client_cpu_start_ = 0, lane_cpu_start_ = 0;
  std::vector<std::unique_ptr<v1::Query::Stub>> stubs_;
  std::mutex mu_;
  std::condition_variable done_;
  std::vector<std::mt19937> rngs_;
  std::vector<double> latencies_;  // per call
  int64_t tiles_ = 0;              // parts answered (one per tile here)
  double bytes_ = 0;
  int errors_ = 0;
  int in_flight_ = 0;
  bool closed_ = true;
  const std::atomic<bool>* stop_ = nullptr;
  Clock::time_point start_, end_, last_done_;
};

// --- ingest ---------------------------------------------------------------------------------

class SyntheticScans : public client::ScanSource {
 public:
  explicit SyntheticScans(int count) : count_(count) {}
  size_t size() const override { return static_cast<size_t>(count_); }
  absl::StatusOr<client::Scan> Get(size_t index) override {
    client::Scan scan;
    scan.stamp_ns = 1'000'000'000LL * (static_cast<int64_t>(index) + 1);
    scan.odom_pose.translation = {0.2 * static_cast<double>(index), 0.0, 0.0};
    scan.cloud = TileCloud(static_cast<int>(1000 + index), 20000);
    return scan;
  }

 private:
  int count_;
};

// Waits until no scan of `map` awaits registration (so that one measurement's registration
// backlog does not slow the next one down).
void WaitRegistered(client::Client& client, const std::string& map) {
  for (int i = 0; i < 6000; ++i) {
    auto info = client.GetMapInfo(map);
    if (!info.ok() || info->pending == 0) return;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
}

// Scans stored per second (RECEIVED acks; registration runs behind) into a fresh map.
double IngestRate(const std::string& address, const std::string& map, int scans) {
  client::Client client(OwnChannel(address));
  if (!client.CreateMap(map, "ingest under read load").ok()) return 0.0;
  client::UploadOptions options;
  options.wait_for_registration = false;
  client::ScanUploader uploader(client, {map, "bench-robot", map + ".run"}, options);
  SyntheticScans source(scans);
  const auto start = Clock::now();
  const client::UploadResult result = uploader.Run(source);
  const double secs = SecondsSince(start);
  if (!result.status.ok()) {
    std::cerr << "query_bench: upload failed: " << result.status << "\n";
    return 0.0;
  }
  return static_cast<double>(result.summary.acked) / secs;
}

std::vector<double> Field(const std::vector<Rate>& v, double Rate::*f) {
  std::vector<double> x;
  for (const Rate& r : v) x.push_back(r.*f);
  return x;
}

// A daemon the ingest phases run against, with its figures.
// --ab-secure: a CA, a server certificate for 127.0.0.1 and an admin token in `dir` (openssl),
// the flags that make daemon B serve them into *args, and what its readers need into *secured.
bool MakeSecurity(const testing::TempDir& dir, bool tls, std::vector<std::string>* args,
                  Secured* secured) {
  const std::string d = dir.path();
  const std::string script =
      "cd " + d +
      " && openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 "
      "-nodes -keyout ca.key -out ca.pem -days 2 -subj /CN=bench-ca && openssl req -newkey ec "
      "-pkeyopt ec_paramgen_curve:prime256v1 -nodes -keyout b.key -out b.csr -subj /CN=b && "
      "printf 'subjectAltName=IP:127.0.0.1\\n' > san.ext && openssl x509 -req -in b.csr -CA "
      "ca.pem -CAkey ca.key -CAcreateserial -out b.pem -days 2 -extfile san.ext && "
      "openssl rand -hex 32 > token";
  std::string output;
  if (testing::RunCommand({"/bin/sh", "-c", script + " 2>&1"}, &output) != 0) {
    std::fprintf(stderr, "query_bench: openssl failed:\n%s", output.c_str());
    return false;
  }
  auto read = [](const std::string& path) {
    std::ifstream in(path);
    std::stringstream content;
    content << in.rdbuf();
    return content.str();
  };
  secured->token = std::string(absl::StripAsciiWhitespace(read(d + "/token")));
  args->insert(args->end(), {"--admin-token-file", d + "/token"});
  if (!tls) return true;
  secured->ca_pem = read(d + "/ca.pem");
  secured->ca_path = d + "/ca.pem";
  args->insert(args->end(), {"--tls-cert", d + "/b.pem", "--tls-key", d + "/b.key"});
  return true;
}

struct Daemon {
  std::string label;
  testing::ServerProcess* server;
  std::vector<double> alone, closed8, open64;
  // The alone rate measured right before each closed8 / open64 figure (pairs a few seconds
  // apart: the shared machine's other load drifts less between the two).
  std::vector<double> alone_before_closed8, alone_before_open64;
  std::vector<double> reader_tiles;  // the 8 closed-loop readers' tiles/s during ingest
};

// The keys of the bench's `count` tiles (PrepareTiles).
std::vector<core::TileKey> BenchKeys(int count) {
  std::vector<core::TileKey> keys;
  for (int i = 0; i < count; ++i) {
    core::TileKey key;
    key.ix = i % 8;
    key.iy = i / 8;
    keys.push_back(key);
  }
  return keys;
}

// --reader-child ADDRESS MODE RATE TILES: the readers of one ingest phase in their own process
// (MODE 1: 8 closed-loop clients, 2: the 64-client open-loop fleet at RATE). Prints "ready" once
// connected, reads until its stdin closes, then prints the tiles/s it got and exits.
int ReaderChild(const std::string& address, int mode, double rate, int tiles) {
  const std::vector<core::TileKey> keys = BenchKeys(tiles);
  std::atomic<bool> stop{false};
  Load load(address, -1, keys, mode == 1 ? 8 : kOpenLoopClients);
  std::printf("ready\n");
  std::fflush(stdout);
  std::thread watch([&] {
    char c;
    while (read(STDIN_FILENO, &c, 1) > 0) {
    }
    stop = true;
  });
  double tiles_per_s = 0;
  if (mode == 1) {
    tiles_per_s = load.Closed(3600.0, &stop).tiles_per_s;
  } else {
    while (!stop.load()) tiles_per_s = load.Open(rate, 0.5).tiles_per_s;
  }
  watch.join();
  std::printf("%f\n", tiles_per_s);
  return 0;
}

// The readers of an ingest phase in a child process (--reader-process).
class ReaderProcess {
 public:
  ReaderProcess(const std::string& address, int mode, double rate, int tiles) {
    int in[2], out[2];
    if (pipe(in) != 0 || pipe(out) != 0) std::abort();
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, in[0], STDIN_FILENO);
    posix_spawn_file_actions_adddup2(&actions, out[1], STDOUT_FILENO);
    posix_spawn_file_actions_addclose(&actions, in[1]);
    posix_spawn_file_actions_addclose(&actions, out[0]);
    const std::vector<std::string> args = {
        g_self_exe,           "--reader-child",     address,
        std::to_string(mode), std::to_string(rate), std::to_string(tiles)};
    std::vector<char*> argv;
    for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    if (posix_spawn(&pid_, g_self_exe.c_str(), &actions, nullptr, argv.data(), environ) != 0) {
      std::abort();
    }
    posix_spawn_file_actions_destroy(&actions);
    close(in[0]);
    close(out[1]);
    stdin_ = in[1];
    stdout_ = fdopen(out[0], "r");
    char line[64] = {0};
    if (std::fgets(line, sizeof(line), stdout_) == nullptr) std::abort();  // "ready"
  }
  // Stops the readers; their tiles/s.
  double Stop() {
    close(stdin_);
    char line[64] = {0};
    const double tiles_per_s =
        std::fgets(line, sizeof(line), stdout_) != nullptr ? std::atof(line) : 0.0;
    std::fclose(stdout_);
    int status = 0;
    waitpid(pid_, &status, 0);
    return tiles_per_s;
  }

 private:
  pid_t pid_ = -1;
  int stdin_ = -1;
  FILE* stdout_ = nullptr;
};

// One ingest phase of one repeat against `d`, into a fresh map: 0 alone, 1 under 8 closed-loop
// readers, 2 under the open-loop fleet at `fleet_rate`.
void MeasureIngest(Daemon& d, const std::vector<core::TileKey>& keys, double fleet_rate, int scans,
                   int repeat, int mode, bool reader_process) {
  const std::string address = d.server->address();
  client::Client admin(OwnChannel(address));
  const std::string n = std::to_string(repeat);
  const std::string map = (mode == 0 ? "alone" : mode == 1 ? "closed" : "open") + n;
  if (mode == 0) {
    d.alone.push_back(IngestRate(address, map, scans));
    WaitRegistered(admin, map);
    return;
  }
  if (reader_process) {
    // The readers connected first, in their own process; then the upload.
    ReaderProcess readers(address, mode, fleet_rate, static_cast<int>(keys.size()));
    const double rate = IngestRate(address, map, scans);
    const double read = readers.Stop();
    if (mode == 1) d.reader_tiles.push_back(read);
    (mode == 1 ? d.closed8 : d.open64).push_back(rate);
    WaitRegistered(admin, map);
    return;
  }
  std::atomic<bool> stop{false};
  double rate = 0;
  std::thread ingest([&] {
    rate = IngestRate(address, map, scans);
    stop = true;
  });
  if (mode == 1) {
    Load readers(address, d.server->pid(), keys, 8);
    d.reader_tiles.push_back(readers.Closed(3600.0, &stop).tiles_per_s);
  } else {
    Load fleet(address, d.server->pid(), keys, kOpenLoopClients);
    while (!stop.load()) fleet.Open(fleet_rate, 0.5);
  }
  ingest.join();
  (mode == 1 ? d.closed8 : d.open64).push_back(rate);
  WaitRegistered(admin, map);
}

// What --json writes: the closed-loop rows of each daemon, per repeat.
struct JsonRows {
  std::vector<std::string> names;                        // per daemon: what it is
  std::vector<int> clients;                              // of the one-tile rows, in order
  std::vector<std::vector<std::vector<Rate>>> one_tile;  // [row][daemon][repeat]
};

// The daemon `bin` started with `args`, as the report names it.
std::string DaemonName(const std::string& bin, const std::vector<std::string>& args) {
  std::string name = std::filesystem::path(bin).filename().string();
  return args.empty() ? name : name + " " + absl::StrJoin(args, " ");
}

// The closed-loop figures: A beside B (when there is one) and beside loopback TCP, and the
// latency per client count.
void AddQueriesToJson(const JsonRows& rows, const std::vector<double>& loopback_mbps,
                      double tile_kb, bench::JsonReport* json) {
  const std::string& a = rows.names[0];
  for (size_t row = 0; row < rows.clients.size(); ++row) {
    const std::vector<std::vector<Rate>>& runs = rows.one_tile[row];
    const std::string what = absl::StrFormat(
        "GetTiles of one %.1f KB tile, closed-loop clients: %d", tile_kb, rows.clients[row]);
    json->AddFigure(what + ": MB/s", "MB/s", true, Field(runs[0], &Rate::mb_per_s),
                    "loopback TCP (1 stream, 64 KiB writes)", loopback_mbps);
    if (runs.size() < 2) continue;
    json->AddFigure(what + ": tiles/s", "tiles/s", true, Field(runs[0], &Rate::tiles_per_s),
                    rows.names[1], Field(runs[1], &Rate::tiles_per_s));
    json->AddFigure(what + ": p99 latency", "ms", false, Field(runs[0], &Rate::p99_ms),
                    rows.names[1], Field(runs[1], &Rate::p99_ms));
  }
  bench::PlotAxes axes;
  axes.title = "Query latency against the number of clients (closed loop, one tile per call)";
  axes.x_label = "closed-loop clients";
  axes.y_label = "latency per call (ms)";
  axes.log_x = true;
  axes.log_y = true;
  json->AddPlot("query_latency", axes);
  std::vector<double> x(rows.clients.begin(), rows.clients.end());
  for (size_t d = 0; d < rows.names.size(); ++d) {
    for (const auto& [label, field] :
         {std::pair{"p50", &Rate::p50_ms}, std::pair{"p99", &Rate::p99_ms}}) {
      std::vector<std::vector<double>> y;  // [repeat][row]
      for (size_t row = 0; row < rows.clients.size(); ++row) {
        const std::vector<double> v = Field(rows.one_tile[row][d], field);
        y.resize(v.size());
        for (size_t r = 0; r < v.size(); ++r) y[r].push_back(v[r]);
      }
      json->AddLine("query_latency", (d == 0 ? a : rows.names[d]) + " " + label, x, y);
    }
  }
}

// Per pair, the kept share under load (`loaded[r] / alone[r]`, alone measured right before):
// less sensitive to the shared machine's slow swings than a ratio of medians.
std::vector<double> Kept(const std::vector<double>& loaded, const std::vector<double>& alone) {
  std::vector<double> kept;
  for (size_t r = 0; r < std::min(loaded.size(), alone.size()); ++r) {
    if (alone[r] > 0) kept.push_back(100.0 * loaded[r] / alone[r]);
  }
  return kept;
}

int Run(const Options& o) {
  testing::TempDir dir;
  const std::string db = dir.File("bench.sqlite");
  const double tile_bytes = PrepareTiles(db, o.tiles);
  const std::vector<core::TileKey> keys = BenchKeys(o.tiles);
  std::printf(
      "query_bench: %d tiles of %.1f KB mean (Draco, 16-bit), %.1f s per point, median of "
      "%d (min-max)\n",
      o.tiles, tile_bytes / 1024.0, o.seconds, o.repeats);

  std::vector<double> loop;
  for (int r = 0; r < o.repeats; ++r)
    loop.push_back(LoopbackMBps(o.smoke ? (16u << 20) : (512u << 20)));
  const double loopback = Median(loop);
  std::vector<Rate> sq;
  for (int r = 0; r < o.repeats; ++r) sq.push_back(SqliteRate(db, o.seconds));
  std::printf("baseline loopback TCP (1 stream, 64 KiB writes): %s MB/s\n",
              Spread(loop, 0).c_str());
  std::printf(
      "baseline bare SQLite read (1 connection):       %s tiles/s, %s MB/s, p50 %.3f ms, "
      "p99 %.3f ms\n",
      Spread(Field(sq, &Rate::tiles_per_s), 0).c_str(),
      Spread(Field(sq, &Rate::mb_per_s), 0).c_str(), Median(Field(sq, &Rate::p50_ms)),
      Median(Field(sq, &Rate::p99_ms)));

  // The hybrid pass is off: this measures queries and ingest, not segmentation.
  std::vector<std::string> args = {"--hybrid-pass", "off"};
  args.insert(args.end(), o.server_args.begin(), o.server_args.end());
  testing::ServerProcess server(o.server_bin, db, dir.path());
  if (!server.Start(0, args)) return 1;
  std::printf("server pid %d\n", static_cast<int>(server.pid()));
  {
    Load warm(server.address(), server.pid(), keys, 4);
    warm.Closed(std::min(o.seconds, 1.0));  // warm the tile cache
  }
  std::vector<Daemon> daemons;
  daemons.push_back({"A", &server, {}, {}, {}, {}, {}, {}});
  JsonRows json_rows;
  json_rows.names.push_back(DaemonName(o.server_bin, {}));
  // With --ab-args / --ab-bin: a second daemon B (its own copy of the database) that every phase
  // also runs against, interleaved repeat by repeat.
  std::unique_ptr<testing::ServerProcess> other;
  if (o.ab) {
    const std::string other_db = dir.File("bench_b.sqlite");
    PrepareTiles(other_db, o.tiles);
    std::vector<std::string> other_args = {"--hybrid-pass", "off"};
    other_args.insert(other_args.end(), o.server_args.begin(), o.server_args.end());
    other_args.insert(other_args.end(), o.ab_args.begin(), o.ab_args.end());
    const std::string& bin = o.ab_bin.empty() ? o.server_bin : o.ab_bin;
    Secured secured;
    if (o.ab_secure && !MakeSecurity(dir, o.ab_tls, &other_args, &secured)) return 1;
    other = std::make_unique<testing::ServerProcess>(bin, other_db, dir.path());
    if (!other->Start(0, other_args)) return 1;
    if (o.ab_secure) {
      if (!UseOperatorToken(other->address(), &secured)) return 1;
      g_secured[other->address()] = secured;
    }
    std::printf("server B pid %d\n", static_cast<int>(other->pid()));
    Load warm(other->address(), other->pid(), keys, 4);
    warm.Closed(std::min(o.seconds, 1.0));
    daemons.push_back({"B", other.get(), {}, {}, {}, {}, {}, {}});
    json_rows.names.push_back(DaemonName(bin, o.ab_args));
    std::printf("A: %s %s\nB: %s %s\n", o.server_bin.c_str(), absl::StrJoin(args, " ").c_str(),
                bin.c_str(), absl::StrJoin(other_args, " ").c_str());
  }
  // "64" for A alone, "64 A" / "64 B" with two daemons.
  auto labelled = [&](const std::string& row, const Daemon& d) {
    return daemons.size() == 1 ? row : row + " " + d.label;
  };

  double best = 0;
  if (o.queries) {
    std::printf("\nclosed loop (each client sends its next request when the answer is complete)\n");
    std::printf("%-8s %22s %22s %20s %20s %12s %11s %11s %6s\n", "CLIENTS", "TILES/S", "MB/S",
                "P50 MS", "P99 MS", "MB/S / LOOP", "SERVER CPU", "CLIENT CPU", "LANE");
    // The last rows: the operator pattern, a region of `region_tiles` tiles in one GetTiles stream
    // (latency per call, tiles/s and CPU per tile).
    const int region = std::min(o.region_tiles, o.tiles);
    std::vector<std::pair<int, int>> closed_rows;
    for (int clients : o.clients) closed_rows.push_back({clients, 1});
    for (int clients : {1, 8, 64}) closed_rows.push_back({clients, region});
    for (const auto& [clients, per_call] : closed_rows) {
      const std::string label =
          per_call == 1 ? std::to_string(clients) : absl::StrFormat("%d x%d", clients, per_call);
      if (!o.rows.empty() &&
          std::find(o.rows.begin(), o.rows.end(),
                    per_call == 1 ? label : absl::StrFormat("%dx%d", clients, per_call)) ==
              o.rows.end()) {
        continue;
      }
      std::vector<std::unique_ptr<Load>> loads;
      for (const Daemon& d : daemons) {
        loads.push_back(
            std::make_unique<Load>(d.server->address(), d.server->pid(), keys, clients, per_call));
      }
      std::vector<std::vector<Rate>> runs(daemons.size());
      for (int r = 0; r < o.repeats; ++r) {
        for (size_t i = 0; i < daemons.size(); ++i) runs[i].push_back(loads[i]->Closed(o.seconds));
      }
      if (per_call == 1) {
        json_rows.clients.push_back(clients);
        json_rows.one_tile.push_back(runs);
      }
      for (size_t i = 0; i < daemons.size(); ++i) {
        const double mbps = Median(Field(runs[i], &Rate::mb_per_s));
        std::printf("%-8s %22s %22s %20s %20s %11.0f%% %8.0f us %8.0f us %5.0f%%\n",
                    labelled(label, daemons[i]).c_str(),
                    Spread(Field(runs[i], &Rate::tiles_per_s), 0).c_str(),
                    Spread(Field(runs[i], &Rate::mb_per_s), 1).c_str(),
                    Spread(Field(runs[i], &Rate::p50_ms), 2).c_str(),
                    Spread(Field(runs[i], &Rate::p99_ms), 2).c_str(), 100.0 * mbps / loopback,
                    Median(Field(runs[i], &Rate::server_cpu_us)),
                    Median(Field(runs[i], &Rate::client_cpu_us)),
                    100.0 * Median(Field(runs[i], &Rate::lane_share)));
      }
    }
    std::printf("(LANE: the share of the server's CPU time spent on its query lane threads)\n");
    std::printf(
        "(\"C xN\": C clients, each asking for a region of N tiles per GetTiles call; "
        "latencies per call)\n");

    if (o.open_loop) {
      std::printf(
          "\nopen loop (%d clients, Poisson arrivals; latency from the scheduled send time)\n",
          kOpenLoopClients);
      std::printf("%-14s %22s %20s %20s %8s %11s\n", "OFFERED/S", "TILES/S", "P50 MS", "P99 MS",
                  "P99<=5", "SERVER CPU");
      std::vector<std::unique_ptr<Load>> loads;
      for (const Daemon& d : daemons) {
        loads.push_back(
            std::make_unique<Load>(d.server->address(), d.server->pid(), keys, kOpenLoopClients));
      }
      std::vector<double> best_of(daemons.size(), 0.0);
      for (const double rate : o.rates) {
        std::vector<std::vector<Rate>> runs(daemons.size());
        for (int r = 0; r < o.repeats; ++r) {
          for (size_t i = 0; i < daemons.size(); ++i) {
            runs[i].push_back(loads[i]->Open(rate, o.seconds));
          }
        }
        for (size_t i = 0; i < daemons.size(); ++i) {
          const double p99 = Median(Field(runs[i], &Rate::p99_ms));
          if (p99 <= kP99TargetMs) best_of[i] = std::max(best_of[i], rate);
          std::printf("%-14s %22s %20s %20s %8s %8.0f us\n",
                      labelled(absl::StrFormat("%.0f", rate), daemons[i]).c_str(),
                      Spread(Field(runs[i], &Rate::tiles_per_s), 0).c_str(),
                      Spread(Field(runs[i], &Rate::p50_ms), 2).c_str(),
                      Spread(Field(runs[i], &Rate::p99_ms), 2).c_str(),
                      p99 <= kP99TargetMs ? "yes" : "no",
                      Median(Field(runs[i], &Rate::server_cpu_us)));
        }
      }
      for (size_t i = 0; i < daemons.size(); ++i) {
        std::printf(
            "%shighest offered rate with median p99 <= %.0f ms at %d clients: %.0f tiles/s (%.0f "
            "MB/s, %.0f%% of loopback)\n",
            daemons.size() == 1 ? "" : (daemons[i].label + ": ").c_str(), kP99TargetMs,
            kOpenLoopClients, best_of[i], best_of[i] * tile_bytes / 1e6,
            100.0 * best_of[i] * tile_bytes / 1e6 / loopback);
      }
      best = best_of[0];
    }
  }

  // Ingest alone, then under 8 closed-loop readers, then under the 64-client open-loop load at
  // the rate found above for A (alternating, median of the repeats), against every daemon,
  // interleaved repeat by repeat.
  bench::JsonReport json(o.queries ? "queries" : "ingest",
                         o.queries ? "Queries of hybridmapd against the gRPC floor and loopback TCP"
                                   : "Ingest of hybridmapd under read load",
                         o.argc, o.argv);
  json.SetRuns(o.repeats);
  json.SetWork(o.queries
                   ? absl::StrFormat("%d tiles of %.1f KB (Draco, 16-bit), %g s per measurement",
                                     o.tiles, tile_bytes / 1024.0, o.seconds)
                   : absl::StrFormat("%d synthetic scans of 20k points uploaded per "
                                     "measurement, alone and under readers, alternating",
                                     o.ingest_scans));
  if (!json_rows.one_tile.empty()) AddQueriesToJson(json_rows, loop, tile_bytes / 1024.0, &json);
  if (!o.ingest) {
    if (other && other->Terminate() != 0) return 1;
    if (!json.Write(o.json_path)) return 1;
    return server.Terminate() == 0 ? 0 : 1;
  }
  const double fleet_rate = best > 0 ? best : o.rates.front();
  // Per repeat and load, daemon by daemon: alone, then under the load right after it, A and B back
  // to back, so that each pair (and A against B) sees about the same machine load.
  for (int r = 0; r < o.repeats; ++r) {
    for (int mode = 1; mode < 3; ++mode) {
      for (Daemon& d : daemons) {
        MeasureIngest(d, keys, fleet_rate, o.ingest_scans, 2 * r + mode - 1, 0, false);
        (mode == 1 ? d.alone_before_closed8 : d.alone_before_open64).push_back(d.alone.back());
        MeasureIngest(d, keys, fleet_rate, o.ingest_scans, r, mode, o.reader_process);
      }
    }
  }
  std::printf("\ningest (scans of 20k points stored/s)\n");
  for (const Daemon& d : daemons) {
    const double a = Median(d.alone);
    std::printf(
        "%s: alone %s; under 8 closed-loop readers %s (%.0f%% of alone; the readers got "
        "%s tiles/s); under the open-loop fleet at %.0f tiles/s %s (%.0f%% of alone)\n",
        d.label.c_str(), Spread(d.alone, 1).c_str(), Spread(d.closed8, 1).c_str(),
        a > 0 ? 100.0 * Median(d.closed8) / a : 0.0, Spread(d.reader_tiles, 0).c_str(), fleet_rate,
        Spread(d.open64, 1).c_str(), a > 0 ? 100.0 * Median(d.open64) / a : 0.0);
    std::printf(
        "%s: kept per pair (loaded / alone measured right before it): under 8 readers %s "
        "%%, under the fleet %s %%\n",
        d.label.c_str(), Spread(Kept(d.closed8, d.alone_before_closed8), 0).c_str(),
        Spread(Kept(d.open64, d.alone_before_open64), 0).c_str());
  }
  json.AddFigure("ingest (scans stored/s) under 8 closed-loop readers", "scans/s", true,
                 daemons[0].closed8, "ingest alone, right before", daemons[0].alone_before_closed8);
  json.AddFigure(
      absl::StrFormat("ingest (scans stored/s) under 64 open-loop readers at %.0f tiles/s",
                      fleet_rate),
      "scans/s", true, daemons[0].open64, "ingest alone, right before",
      daemons[0].alone_before_open64);
  if (!json.Write(o.json_path)) return 1;
  if (other && other->Terminate() != 0) return 1;
  return server.Terminate() == 0 ? 0 : 1;
}

}  // namespace
}  // namespace hybridmap

int main(int argc, char** argv) {
  hybridmap::Options o;
  o.argc = argc;
  o.argv = argv;
  hybridmap::g_self_exe = argv[0];
  if (argc == 6 && std::string(argv[1]) == "--reader-child") {
    absl::SetMutexDeadlockDetectionMode(absl::OnDeadlockCycle::kIgnore);
    return hybridmap::ReaderChild(argv[2], std::atoi(argv[3]), std::atof(argv[4]),
                                  std::atoi(argv[5]));
  }
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "query_bench: %s needs a value\n", arg.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (arg == "--seconds")
      o.seconds = std::atof(next().c_str());
    else if (arg == "--repeats")
      o.repeats = std::atoi(next().c_str());
    else if (arg == "--tiles")
      o.tiles = std::atoi(next().c_str());
    else if (arg == "--ingest-scans")
      o.ingest_scans = std::max(1, std::atoi(next().c_str()));
    else if (arg == "--server-bin")
      o.server_bin = next();
    else if (arg == "--server-args")
      o.server_args = absl::StrSplit(next(), ' ', absl::SkipEmpty());
    else if (arg == "--ab-args") {
      o.ab = true;
      o.ab_args = absl::StrSplit(next(), ' ', absl::SkipEmpty());
    } else if (arg == "--ab-secure" || arg == "--ab-auth") {
      o.ab = true;
      o.ab_secure = true;
      o.ab_tls = arg == "--ab-secure";
    } else if (arg == "--ab-bin") {
      o.ab = true;
      o.ab_bin = next();
    } else if (arg == "--region-tiles")
      o.region_tiles = std::atoi(next().c_str());
    else if (arg == "--client-window")
      hybridmap::g_client_window = std::atoi(next().c_str());
    else if (arg == "--client-frame")
      hybridmap::g_client_frame = std::atoi(next().c_str());
    else if (arg == "--client-no-bdp")
      hybridmap::g_client_bdp = false;
    else if (arg == "--no-ingest")
      o.ingest = false;
    else if (arg == "--no-open")
      o.open_loop = false;
    else if (arg == "--reader-process")
      o.reader_process = true;
    else if (arg == "--rows")
      o.rows = absl::StrSplit(next(), ',', absl::SkipEmpty());
    else if (arg == "--ingest-only")
      o.queries = false;
    else if (arg == "--json")
      o.json_path = next();
    else if (arg == "--clients") {
      o.clients.clear();
      for (absl::string_view c : absl::StrSplit(next(), ',', absl::SkipEmpty())) {
        o.clients.push_back(std::atoi(std::string(c).c_str()));
      }
    } else if (arg == "--rates") {
      o.rates.clear();
      for (absl::string_view r : absl::StrSplit(next(), ',')) {
        o.rates.push_back(std::atof(std::string(r).c_str()));
      }
    } else if (arg == "--smoke") {
      o.smoke = true;
      o.seconds = 0.2;
      o.repeats = 1;
      o.tiles = 8;
      o.ingest_scans = 3;
      o.rates = {200};
      o.region_tiles = 4;
    } else {
      std::fprintf(stderr,
                   "usage: query_bench [--seconds S] [--repeats N] [--tiles T] [--ingest-scans N] "
                   "[--rates R1,R2,...] "
                   "[--server-bin HYBRIDMAPD] [--server-args \"FLAGS\"] [--ab-args \"FLAGS\"] "
                   "[--ab-bin HYBRIDMAPD] [--ab-secure|--ab-auth] "
                   "[--region-tiles N] [--client-window BYTES] [--client-frame BYTES] "
                   "[--client-no-bdp] [--no-ingest] [--ingest-only] [--rows 1,8,64,64x16] "
                   "[--no-open] [--reader-process] [--smoke] [--clients 1,8,64] [--json FILE]\n");
      return 2;
    }
  }
  if (o.ab_secure && o.ingest) {
    std::fprintf(stderr, "query_bench: --ab-secure measures queries only; add --no-ingest\n");
    return 2;
  }
  setvbuf(stdout, nullptr, _IOLBF, 0);
  // As in hybridmapd: Debian's Abseil tracks every Mutex acquisition for deadlock detection,
  // which would make the clients' gRPC calls several times dearer than a real client's.
  absl::SetMutexDeadlockDetectionMode(absl::OnDeadlockCycle::kIgnore);
  return hybridmap::Run(o);
}
