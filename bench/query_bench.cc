// Query throughput of the real hybridmapd on realistic tiles (Draco, 50–100 KB), beside two
// baselines measured in the same run: the raw loopback TCP rate (one socket, 64 KiB writes) and
// the bare SQLite read rate (SELECT payload by id on the same file). Also ingest throughput
// (scans stored per second) with and without a read load of 8 clients.
//
//   query_bench [--seconds S] [--repeats N] [--tiles T] [--smoke]
//
// Figures are medians over the repeats. Nothing is asserted: this is a benchmark (--smoke runs
// every step briefly so that ctest keeps it working).
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sqlite3.h>
#include <sys/socket.h>
#include <unistd.h>

#include <grpcpp/create_channel.h>
#include <grpcpp/security/credentials.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <iostream>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_format.h"
#include "client/client.h"
#include "client/scan_uploader.h"
#include "core/draco_codec.h"
#include "storage/map_store.h"
#include "tests/testing/server_process.h"

namespace hybridmap {
namespace {

using Clock = std::chrono::steady_clock;

struct Options {
  double seconds = 3.0;
  int repeats = 3;
  int tiles = 64;
  int ingest_scans = 24;
  bool smoke = false;
};

double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v.size() % 2 == 1 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(q * static_cast<double>(v.size())))];
}

double SecondsSince(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

// A tile as the worker writes it: wall and floor surfaces of an 8 m cube, 16-bit Draco.
core::PointCloud TileCloud(int seed, int points) {
  std::mt19937 rng(static_cast<uint32_t>(seed));
  std::uniform_real_distribution<float> u(0.0f, 8.0f);
  std::normal_distribution<float> noise(0.0f, 0.004f);
  core::PointCloud cloud;
  for (int i = 0; i < points; ++i) {
    const float a = u(rng), b = u(rng);
    if (i % 3 == 0) cloud.points.emplace_back(a, b, noise(rng));
    else if (i % 3 == 1) cloud.points.emplace_back(a, 0.5f + noise(rng), b * 0.4f);
    else cloud.points.emplace_back(7.5f + noise(rng), a, b * 0.4f);
  }
  return cloud;
}

// Writes `count` tiles of 50–100 KB into map "bench" (one version); returns the mean tile bytes.
double PrepareTiles(const std::string& db, int count) {
  storage::MapStoreOptions so;
  so.path = db;
  so.synchronous_full = false;
  auto store = storage::MapStore::Open(so);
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
  double tiles_per_s = 0;
  double mb_per_s = 0;
  double p50_ms = 0;
  double p99_ms = 0;
};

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
  return {static_cast<double>(lat.size()) / secs, bytes / secs / 1e6, Percentile(lat, 0.5),
          Percentile(lat, 0.99)};
}

// --- the server -------------------------------------------------------------------------------

std::shared_ptr<grpc::Channel> OwnChannel(const std::string& address) {
  grpc::ChannelArguments args;
  args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);  // one TCP connection per client
  args.SetMaxReceiveMessageSize(8 << 20);
  return grpc::CreateCustomChannel(address, grpc::InsecureChannelCredentials(), args);
}

// `clients` threads, each on its own connection, fetch random tiles (GetTiles, one key) for
// `seconds`.
Rate QueryRate(const std::string& address, const std::vector<core::TileKey>& keys, int clients,
               double seconds, const std::atomic<bool>* stop_early = nullptr) {
  std::vector<std::vector<double>> lat(static_cast<size_t>(clients));
  std::vector<double> bytes(static_cast<size_t>(clients), 0.0);
  std::atomic<int> errors{0};
  std::vector<std::thread> threads;
  const auto start = Clock::now();
  for (int c = 0; c < clients; ++c) {
    threads.emplace_back([&, c] {
      client::Client client(OwnChannel(address));
      std::mt19937 rng(static_cast<uint32_t>(c + 7));
      while (SecondsSince(start) < seconds && (stop_early == nullptr || !stop_early->load())) {
        const auto t = Clock::now();
        auto tiles = client.GetTiles("bench", {keys[rng() % keys.size()]}, 1);
        if (!tiles.ok()) {
          ++errors;
          continue;
        }
        lat[static_cast<size_t>(c)].push_back(SecondsSince(t) * 1e3);
        for (const auto& part : tiles->front().parts) bytes[static_cast<size_t>(c)] += part.data.size();
      }
    });
  }
  for (std::thread& t : threads) t.join();
  const double secs = SecondsSince(start);
  std::vector<double> all;
  double total = 0;
  for (int c = 0; c < clients; ++c) {
    all.insert(all.end(), lat[static_cast<size_t>(c)].begin(), lat[static_cast<size_t>(c)].end());
    total += bytes[static_cast<size_t>(c)];
  }
  if (errors > 0) std::cerr << "query_bench: " << errors << " failed calls\n";
  return {static_cast<double>(all.size()) / secs, total / secs / 1e6, Percentile(all, 0.5),
          Percentile(all, 0.99)};
}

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

int Run(const Options& o) {
  testing::TempDir dir;
  const std::string db = dir.File("bench.sqlite");
  const double tile_bytes = PrepareTiles(db, o.tiles);
  std::vector<core::TileKey> keys;
  for (int i = 0; i < o.tiles; ++i) {
    core::TileKey key;
    key.ix = i % 8;
    key.iy = i / 8;
    keys.push_back(key);
  }
  std::printf("query_bench: %d tiles of %.1f KB mean (Draco, 16-bit), %.1f s per point, median of "
              "%d\n",
              o.tiles, tile_bytes / 1024.0, o.seconds, o.repeats);

  std::vector<double> loop;
  for (int r = 0; r < o.repeats; ++r) loop.push_back(LoopbackMBps(o.smoke ? (16u << 20) : (512u << 20)));
  const double loopback = Median(loop);
  std::vector<Rate> sq;
  for (int r = 0; r < o.repeats; ++r) sq.push_back(SqliteRate(db, o.seconds));
  auto med = [](const std::vector<Rate>& v, double Rate::*f) {
    std::vector<double> x;
    for (const Rate& r : v) x.push_back(r.*f);
    return Median(x);
  };
  std::printf("baseline loopback TCP (1 stream, 64 KiB writes): %.0f MB/s\n", loopback);
  std::printf("baseline bare SQLite read (1 connection):       %.0f tiles/s, %.0f MB/s, p50 %.3f ms, "
              "p99 %.3f ms\n",
              med(sq, &Rate::tiles_per_s), med(sq, &Rate::mb_per_s), med(sq, &Rate::p50_ms),
              med(sq, &Rate::p99_ms));

  testing::ServerProcess server(HYBRIDMAPD_PATH, db, dir.path());
  // The hybrid pass is off: this measures queries and ingest, not segmentation.
  if (!server.Start(0, {"--hybrid-pass", "off"})) return 1;
  QueryRate(server.address(), keys, 4, std::min(o.seconds, 1.0));  // warm the tile cache

  std::printf("%-8s %10s %10s %9s %9s %14s\n", "CLIENTS", "TILES/S", "MB/S", "P50 MS", "P99 MS",
              "MB/S / LOOP");
  for (const int clients : {1, 8, 64}) {
    std::vector<Rate> runs;
    for (int r = 0; r < o.repeats; ++r) runs.push_back(QueryRate(server.address(), keys, clients, o.seconds));
    const double mbps = med(runs, &Rate::mb_per_s);
    std::printf("%-8d %10.0f %10.1f %9.2f %9.2f %13.0f%%\n", clients, med(runs, &Rate::tiles_per_s),
                mbps, med(runs, &Rate::p50_ms), med(runs, &Rate::p99_ms), 100.0 * mbps / loopback);
  }

  // Ingest alone, then under 8 reading clients (alternating, median of the repeats).
  std::vector<double> alone, loaded;
  for (int r = 0; r < o.repeats; ++r) {
    client::Client admin(OwnChannel(server.address()));
    alone.push_back(IngestRate(server.address(), "alone" + std::to_string(r), o.ingest_scans));
    WaitRegistered(admin, "alone" + std::to_string(r));
    std::atomic<bool> stop{false};
    std::thread readers([&] { QueryRate(server.address(), keys, 8, 3600.0, &stop); });
    const double rate = IngestRate(server.address(), "loaded" + std::to_string(r), o.ingest_scans);
    stop = true;
    loaded.push_back(rate);
    readers.join();
    WaitRegistered(admin, "loaded" + std::to_string(r));
  }
  const double a = Median(alone), l = Median(loaded);
  std::printf("ingest (scans of 20k points stored/s): alone %.1f, under 8 readers %.1f (%.0f%% of "
              "alone)\n",
              a, l, a > 0 ? 100.0 * l / a : 0.0);
  return server.Terminate() == 0 ? 0 : 1;
}

}  // namespace
}  // namespace hybridmap

int main(int argc, char** argv) {
  hybridmap::Options o;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto next = [&]() -> double {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "query_bench: %s needs a value\n", arg.c_str());
        std::exit(2);
      }
      return std::atof(argv[++i]);
    };
    if (arg == "--seconds") o.seconds = next();
    else if (arg == "--repeats") o.repeats = static_cast<int>(next());
    else if (arg == "--tiles") o.tiles = static_cast<int>(next());
    else if (arg == "--smoke") {
      o.smoke = true;
      o.seconds = 0.2;
      o.repeats = 1;
      o.tiles = 8;
      o.ingest_scans = 3;
    } else {
      std::fprintf(stderr, "usage: query_bench [--seconds S] [--repeats N] [--tiles T] [--smoke]\n");
      return 2;
    }
  }
  return hybridmap::Run(o);
}
