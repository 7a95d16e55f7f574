// Query.Localize through the real server (not part of ctest): the figure. Simulates a map
// of the lab (LMS200 stop-and-scan runs of some routes, uploaded one robot per route and
// registered), then localises the stops of other runs (other routes, other stop counts: other
// poses) without a guess, against their simulated true poses:
//   - answered within 5 cm / 2° and unique, wrong but unique (must be 0), not unique;
//   - the median latency of the call (client side, the map's grid already cached; the first
//     call, which builds it, is reported apart);
//   - beside it the exhaustive search (BruteForceGlobalSearch) on the same grid, in this process:
//     over the whole map it would take minutes per scan, so it runs over a ±1 m window at every
//     heading around the truth, and its whole-map time is that × (map cells / window cells) (the
//     exhaustive cost is exactly poses × points); the in-process branch and bound is timed too.
//
//   localize_bench [--map-routes 0,1,2,3] [--map-stops 9] [--query 0:25,1:25,2:25,3:25]
//                  [--brute-scans 5] [--json FILE]
#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_split.h"
#include "bench/bench_json.h"
#include "client/client.h"
#include "core/draco_codec.h"
#include "engine/localizer.h"
#include "io/scan_io.h"
#include "mapping/geometry/global_search.h"
#include "tests/testing/server_process.h"

namespace hybridmap {
namespace {

using testing::RunCommand;

constexpr double kMaxErrorM = 0.05;
constexpr double kMaxErrorRad = 2.0 * M_PI / 180.0;
constexpr double kBruteWindowM = 1.0;

struct Flags {
  std::vector<int> map_routes = {0, 1, 2, 3};  // the lab's four routes: the whole lab surveyed
  int map_stops = 9;
  std::vector<std::pair<int, int>> query = {{0, 25}, {1, 25}, {2, 25}, {3, 25}};
  int brute_scans = 5;
  std::string json;
};

bool ParseFlags(int argc, char** argv, Flags* f) {
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string arg = argv[i];
    const std::string value = argv[i + 1];
    if (arg == "--map-routes") {
      f->map_routes.clear();
      for (absl::string_view r : absl::StrSplit(value, ',')) {
        int route = 0;
        if (!absl::SimpleAtoi(r, &route)) return false;
        f->map_routes.push_back(route);
      }
    } else if (arg == "--map-stops") {
      if (!absl::SimpleAtoi(value, &f->map_stops)) return false;
    } else if (arg == "--query") {
      f->query.clear();
      for (absl::string_view q : absl::StrSplit(value, ',')) {
        const std::vector<std::string> parts = absl::StrSplit(q, ':');
        std::pair<int, int> rs;
        if (parts.size() != 2 || !absl::SimpleAtoi(parts[0], &rs.first) ||
            !absl::SimpleAtoi(parts[1], &rs.second)) {
          return false;
        }
        f->query.push_back(rs);
      }
    } else if (arg == "--brute-scans") {
      if (!absl::SimpleAtoi(value, &f->brute_scans)) return false;
    } else if (arg == "--json") {
      f->json = value;
    } else {
      return false;
    }
  }
  return argc % 2 == 1;
}

double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

double MsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

double Yaw(const core::Pose& pose) {
  const Eigen::Matrix3d r = pose.rotation.toRotationMatrix();
  return std::atan2(r(1, 0), r(0, 0));
}

struct QueryScan {
  core::PointCloud cloud;
  core::Pose truth;
  core::Pose extrinsic;
  int route = 0;
};

bool Simulate(const std::string& out, int route, int stops, int seed) {
  std::string log;
  const int rc = RunCommand(
      {HYBRIDMAP_CLI_PATH, "simulate", "--scene", HYBRIDMAP_SOURCE_DIR "/sim/scenes/lab.json",
       "--sensor", "lms200", "--robot", std::to_string(route), "--stops", std::to_string(stops),
       "--seed", std::to_string(seed), "--threads", "2", "--out", out},
      &log);
  if (rc != 0) std::fprintf(stderr, "simulate failed: %s\n", log.c_str());
  return rc == 0;
}

bool ReadQueryRun(const std::string& run, int route, std::vector<QueryScan>* scans) {
  auto files = io::ListScanFiles(run);
  auto truth = io::ReadTumFile(run + "/groundtruth.txt");
  auto extrinsic = io::ReadExtrinsicFile(run + "/extrinsic.txt");
  if (!files.ok() || !truth.ok() || !extrinsic.ok() || files->size() != truth->size()) return false;
  for (size_t i = 0; i < files->size(); ++i) {
    absl::StatusOr<core::PointCloud> cloud = io::ReadScanFile((*files)[i]);
    if (!cloud.ok()) return false;
    scans->push_back({std::move(*cloud), (*truth)[i].pose, *extrinsic, route});
  }
  return true;
}

// The map: one run per route, uploaded as robot r<route> and registered.
bool BuildMap(const testing::TempDir& dir, const testing::ServerProcess& server,
              const Flags& flags) {
  std::string log;
  if (RunCommand({HYBRIDMAP_CLI_PATH, "map", "create", "--server", server.address(), "lab"},
                 &log) != 0) {
    return false;
  }
  for (int route : flags.map_routes) {
    const std::string run = dir.File("map" + std::to_string(route));
    if (!Simulate(run, route, flags.map_stops, 1 + route)) return false;
    if (RunCommand({HYBRIDMAP_CLI_PATH, "upload", "--server", server.address(), "--map", "lab",
                    "--robot", "r" + std::to_string(route), "--wait-registered", run},
                   &log) != 0) {
      std::fprintf(stderr, "upload failed: %s\n", log.c_str());
      return false;
    }
  }
  return true;
}

struct ServerFigures {
  int right_unique = 0;
  int wrong_unique = 0;
  int not_unique = 0;
  double first_ms = 0.0;  // the call that built the grid
  std::vector<double> latency_ms;
};

ServerFigures LocalizeAll(client::Client& client, const std::vector<QueryScan>& scans) {
  ServerFigures f;
  for (size_t i = 0; i < scans.size(); ++i) {
    const QueryScan& s = scans[i];
    client::LocalizeQuery query;
    query.map_id = "lab";
    query.extrinsic = s.extrinsic;
    absl::StatusOr<core::EncodedCloud> encoded = core::EncodeDraco(s.cloud, {});
    if (!encoded.ok()) continue;
    query.scan = std::move(*encoded);
    const auto t0 = std::chrono::steady_clock::now();
    absl::StatusOr<client::LocalizeResult> r = client.Localize(query);
    const double ms = MsSince(t0);
    if (!r.ok()) {
      std::fprintf(stderr, "scan %zu: %s\n", i, r.status().ToString().c_str());
      continue;
    }
    if (r->grid_built) {
      f.first_ms = ms;
    } else {
      f.latency_ms.push_back(ms);
    }
    const double d = (r->pose.translation - s.truth.translation).head<2>().norm();
    const double a = std::abs(std::remainder(Yaw(r->pose) - Yaw(s.truth), 2.0 * M_PI));
    const bool right = d <= kMaxErrorM && a <= kMaxErrorRad;
    f.right_unique += right && r->unique;
    f.wrong_unique += !right && r->unique;
    f.not_unique += !r->unique;
    if (!(right && r->unique)) {
      std::printf(
          "  route %d scan %zu: truth (%.2f, %.2f, %.1f deg) answer (%.2f, %.2f, %.1f deg) "
          "error %.3f m %.2f deg, score %.3f, runner-up %.3f at (%.2f, %.2f, %.1f deg), unique "
          "%d\n",
          s.route, i, s.truth.translation.x(), s.truth.translation.y(), Yaw(s.truth) * 180 / M_PI,
          r->pose.translation.x(), r->pose.translation.y(), Yaw(r->pose) * 180 / M_PI, d,
          a * 180 / M_PI, r->score, r->runner_up_score, r->runner_up.translation.x(),
          r->runner_up.translation.y(), Yaw(r->runner_up) * 180 / M_PI, r->unique);
    }
  }
  return f;
}

// The server's grid, rebuilt here from the map's LOD 0 points tiles (the same projection and
// options): what the exhaustive search runs on.
absl::StatusOr<mapping::GlobalGrid> FetchGrid(client::Client& client,
                                              const engine::LocalizerOptions& options) {
  client::TileQuery query;
  query.map_id = "lab";
  absl::StatusOr<client::TileList> list = client.ListTiles(query);
  if (!list.ok()) return list.status();
  std::vector<core::TileKey> keys;
  for (const client::TileInfo& t : list->tiles) keys.push_back(t.key);
  absl::StatusOr<std::vector<client::Tile>> tiles = client.GetTiles("lab", keys, list->version);
  if (!tiles.ok()) return tiles.status();
  engine::MapProjection projection;
  for (const client::Tile& tile : *tiles) {
    for (const client::TilePartData& part : tile.parts) {
      absl::StatusOr<core::PointCloud> cloud = core::DecodeDraco(part.data, {});
      if (!cloud.ok()) return cloud.status();
      projection.Add(*cloud, options);
    }
  }
  return mapping::GlobalGrid(projection.structure, projection.seen, options.search);
}

struct InProcessFigures {
  std::vector<double> search_ms;        // GlobalSearch, whole map
  std::vector<double> brute_window_ms;  // BruteForceGlobalSearch, ±1 m, every heading
  std::vector<double> brute_map_ms;     // the same, scaled to the whole map
};

InProcessFigures CompareWithBruteForce(const mapping::GlobalGrid& grid,
                                       const std::vector<QueryScan>& scans, int count,
                                       const engine::LocalizerOptions& options) {
  InProcessFigures f;
  const Eigen::Vector4f b = grid.bounds();
  const double res = options.search.resolution_m;
  const double map_cells = std::ceil((b[2] - b[0]) / res) * std::ceil((b[3] - b[1]) / res);
  const double window_cells = std::pow(2.0 * std::ceil(kBruteWindowM / res) + 1.0, 2.0);
  const size_t step = std::max<size_t>(1, scans.size() / static_cast<size_t>(std::max(1, count)));
  for (size_t i = 0; i < scans.size() && f.search_ms.size() < static_cast<size_t>(count);
       i += step) {
    const std::vector<Eigen::Vector2f> points =
        engine::ProjectScan(scans[i].cloud, scans[i].extrinsic, false, options);
    auto t0 = std::chrono::steady_clock::now();
    const auto fast = mapping::GlobalSearch(grid, points, options.search);
    f.search_ms.push_back(MsSince(t0));
    const mapping::GlobalSearchWindow window{mapping::ToPlanarPose(scans[i].truth), kBruteWindowM,
                                             M_PI};
    t0 = std::chrono::steady_clock::now();
    const auto brute = mapping::BruteForceGlobalSearch(grid, points, options.search, window);
    f.brute_window_ms.push_back(MsSince(t0));
    f.brute_map_ms.push_back(f.brute_window_ms.back() * map_cells / window_cells);
    if (!fast.ok() || !brute.ok()) std::fprintf(stderr, "in-process search failed\n");
  }
  return f;
}

int Main(int argc, char** argv) {
  Flags flags;
  if (!ParseFlags(argc, argv, &flags)) {
    std::fprintf(stderr,
                 "usage: localize_bench [--map-routes 0,..] [--map-stops N] [--query R:N,..] "
                 "[--brute-scans N] [--json FILE]\n");
    return 2;
  }
  testing::TempDir dir;
  testing::ServerProcess server(HYBRIDMAPD_PATH, dir.File("map.sqlite"), dir.path());
  if (!server.Start(0, {"--models", "none"}) || !BuildMap(dir, server, flags)) return 1;
  std::vector<QueryScan> scans;
  for (const auto& [route, stops] : flags.query) {
    const std::string run = dir.File("query" + std::to_string(route));
    if (!Simulate(run, route, stops, 100 + route) || !ReadQueryRun(run, route, &scans)) return 1;
  }
  client::Client client(client::CreateChannel(server.address()));
  const ServerFigures s = LocalizeAll(client, scans);
  const engine::LocalizerOptions options;
  absl::StatusOr<mapping::GlobalGrid> grid = FetchGrid(client, options);
  if (!grid.ok()) {
    std::fprintf(stderr, "cannot rebuild the grid: %s\n", grid.status().ToString().c_str());
    return 1;
  }
  const InProcessFigures p = CompareWithBruteForce(*grid, scans, flags.brute_scans, options);
  const double latency = Median(s.latency_ms);
  std::printf(
      "%zu scans: %d within 5 cm / 2 deg and unique (%.1f %%), %d wrong but unique, %d not "
      "unique\nlatency through hybridmapd: median %.1f ms (first call, building the grid: %.1f "
      "ms)\nin process: branch and bound %.1f ms; exhaustive over a +-1 m window at every heading "
      "%.0f ms, over the whole map (scaled) %.0f ms = %.0fx the server's median latency\n",
      scans.size(), s.right_unique, 100.0 * s.right_unique / std::max<size_t>(1, scans.size()),
      s.wrong_unique, s.not_unique, latency, s.first_ms, Median(p.search_ms),
      Median(p.brute_window_ms), Median(p.brute_map_ms), Median(p.brute_map_ms) / latency);
  bench::JsonReport report("localize", "Query.Localize through hybridmapd vs exhaustive search",
                           argc, argv);
  report.SetWork(std::to_string(scans.size()) + " LMS200 stops of the lab against a map of " +
                 std::to_string(flags.map_routes.size()) + " route(s)");
  report.AddFigure("Localize latency (median)", "ms", false, {latency},
                   "exhaustive search, whole map (scaled from a window)", {Median(p.brute_map_ms)});
  server.Terminate();
  return report.Write(flags.json) && s.wrong_unique == 0 ? 0 : 1;
}

}  // namespace
}  // namespace hybridmap

int main(int argc, char** argv) { return hybridmap::Main(argc, argv); }
