// Global localisation benchmark (not part of ctest): GlobalSearch (branch and bound) beside
// BruteForceGlobalSearch (every grid pose) on the same 40 × 20 m floor (the lab scene's size,
// mapping/testing/floor_plan.h), the same scans of random free poses, in one run.
//
//   global_search_bench [--poses N] [--brute-window-m W] [--runs R] [--json FILE]
//
// Two comparisons per pose, each ours beside the exhaustive search on the same input:
//  - the whole map, every heading: the branch and bound is timed; the exhaustive search over the
//    whole map would take minutes per pose (≈ 3·10¹¹ point lookups), so its time is its measured
//    rate (point lookups per second, from the window below) × the lookups the whole map needs;
//  - a window of ± W m (default 1) at every heading around the truth: both are timed, and their
//    answers must be identical (the program exits 1 otherwise).
// Prints the medians and their ratios; --json FILE writes them for tools/bench_report.py.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "bench/bench_json.h"
#include "core/stats.h"
#include "mapping/geometry/global_search.h"
#include "mapping/testing/floor_plan.h"

namespace hybridmap::mapping {
namespace {

struct Flags {
  int poses = 10;
  int runs = 1;
  double brute_window_m = 1.0;
  std::string json;
};

bool ParseFlags(int argc, char** argv, Flags* flags) {
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    const bool has_value = i + 1 < argc;
    if (arg == "--poses" && has_value) {
      flags->poses = std::atoi(argv[++i]);
    } else if (arg == "--runs" && has_value) {
      flags->runs = std::atoi(argv[++i]);
    } else if (arg == "--brute-window-m" && has_value) {
      flags->brute_window_m = std::atof(argv[++i]);
    } else if (arg == "--json" && has_value) {
      flags->json = argv[++i];
    } else {
      std::fprintf(stderr,
                   "usage: global_search_bench [--poses N] [--brute-window-m W] [--runs R] "
                   "[--json FILE]\n");
      return false;
    }
  }
  return flags->poses > 0 && flags->runs > 0 && flags->brute_window_m > 0.0;
}

using core::Median;

template <typename F>
double TimeMs(F&& f) {
  const auto t0 = std::chrono::steady_clock::now();
  f();
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

bool Same(const GlobalMatch& a, const GlobalMatch& b) {
  return a.score == b.score && a.pose.x_m == b.pose.x_m && a.pose.y_m == b.pose.y_m &&
         a.pose.yaw_rad == b.pose.yaw_rad && a.runner_up_score == b.runner_up_score &&
         a.unique == b.unique;
}

// Per run: the medians over the poses.
struct RunFigures {
  double global_ms = 0.0;
  double brute_global_ms = 0.0;  // estimated from the measured rate
  double window_ms = 0.0;
  double brute_window_ms = 0.0;
  int right = 0;  // whole-map answers within 5 cm / 1° and unique
  int wrong_unique = 0;
};

RunFigures RunOnce(const testing::FloorPlan& plan, const GlobalGrid& grid,
                   const GlobalSearchOptions& options, const Flags& flags, uint32_t seed,
                   bool* identical) {
  const Eigen::Vector4f b = grid.bounds();
  const double cells = std::ceil((b[2] - b[0]) / options.resolution_m) *
                       std::ceil((b[3] - b[1]) / options.resolution_m);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> yaw(-M_PI, M_PI);
  std::vector<double> global_ms, brute_global_ms, window_ms, brute_window_ms;
  RunFigures r;
  for (int i = 0; i < flags.poses; ++i) {
    const Eigen::Vector2f p = plan.RandomFree(0.4f, &rng);
    const PlanarPose truth{p.x(), p.y(), yaw(rng)};
    const std::vector<Eigen::Vector2f> scan = plan.Scan(
        truth.x_m, truth.y_m, truth.yaw_rad, 8.0f, static_cast<float>(M_PI / 360.0), 0.01f, rng());
    absl::StatusOr<GlobalMatch> global, window, brute;
    global_ms.push_back(TimeMs([&] { global = GlobalSearch(grid, scan, options); }));
    const GlobalSearchWindow w{truth, flags.brute_window_m, M_PI};
    window_ms.push_back(TimeMs([&] { window = GlobalSearch(grid, scan, options, w); }));
    brute_window_ms.push_back(
        TimeMs([&] { brute = BruteForceGlobalSearch(grid, scan, options, w); }));
    if (!global.ok() || !window.ok() || !brute.ok()) {
      std::fprintf(stderr, "search failed\n");
      std::exit(1);
    }
    *identical = *identical && Same(*window, *brute);
    // The exhaustive search's cost is its poses × points; the whole map has cells / window² as
    // many poses at the same headings.
    const double window_cells =
        std::pow(2.0 * std::ceil(flags.brute_window_m / options.resolution_m) + 1.0, 2.0);
    brute_global_ms.push_back(brute_window_ms.back() * cells / window_cells);
    const bool right =
        std::hypot(global->pose.x_m - truth.x_m, global->pose.y_m - truth.y_m) < 0.05 &&
        std::abs(std::remainder(global->pose.yaw_rad - truth.yaw_rad, 2 * M_PI)) < M_PI / 180.0;
    r.right += right && global->unique;
    r.wrong_unique += !right && global->unique;
  }
  r.global_ms = Median(global_ms);
  r.brute_global_ms = Median(brute_global_ms);
  r.window_ms = Median(window_ms);
  r.brute_window_ms = Median(brute_window_ms);
  return r;
}

int Main(int argc, char** argv) {
  Flags flags;
  if (!ParseFlags(argc, argv, &flags)) return 2;
  const GlobalSearchOptions options;
  const testing::FloorPlan plan = testing::LabSizedFloor();
  GlobalGrid grid(plan.Structure(0.02f), plan.Seen(0.2f), options);
  bench::JsonReport report("global_search", "global localisation: branch and bound vs exhaustive",
                           argc, argv);
  report.SetRuns(flags.runs);
  report.SetWork(std::to_string(flags.poses) + " random poses on a 40 x 20 m floor, 8 m scans");
  std::vector<double> g, bg, w, bw;
  bool identical = true;
  for (int run = 0; run < flags.runs; ++run) {
    const RunFigures r =
        RunOnce(plan, grid, options, flags, 17u + static_cast<uint32_t>(run), &identical);
    g.push_back(r.global_ms);
    bg.push_back(r.brute_global_ms);
    w.push_back(r.window_ms);
    bw.push_back(r.brute_window_ms);
    std::printf(
        "run %d: whole map %.1f ms (exhaustive, estimated: %.0f ms, %.0fx); ±%.1f m window, every "
        "heading %.1f ms (exhaustive, measured: %.0f ms, %.0fx); %d of %d right and unique, %d "
        "wrong and unique\n",
        run, r.global_ms, r.brute_global_ms, r.brute_global_ms / r.global_ms, flags.brute_window_m,
        r.window_ms, r.brute_window_ms, r.brute_window_ms / r.window_ms, r.right, flags.poses,
        r.wrong_unique);
  }
  std::printf(
      "medians over runs: whole map %.1f ms vs %.0f ms (%.0fx); window %.1f ms vs %.0f ms "
      "(%.0fx); window answers identical: %s\n",
      Median(g), Median(bg), Median(bg) / Median(g), Median(w), Median(bw), Median(bw) / Median(w),
      identical ? "yes" : "NO");
  report.AddFigure("global search, whole map (median per pose)", "ms", false, g,
                   "exhaustive (estimated from its measured rate)", bg);
  report.AddFigure("global search, window, every heading (median per pose)", "ms", false, w,
                   "exhaustive (measured)", bw);
  if (!report.Write(flags.json)) return 1;
  return identical ? 0 : 1;
}

}  // namespace
}  // namespace hybridmap::mapping

int main(int argc, char** argv) { return hybridmap::mapping::Main(argc, argv); }
