// Ray casting rate of the simulator in the default lab scene: the budget is 10 LMS200
// stops (~130 000 rays each) or 300 SR4000 frames (176 × 144) in under 10 s on 2 cores.
//
//   raycast_bench --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
//
// "items_per_second" is rays/s. *_Cast: Embree only; *_Scan: rays + sensor model (noise, mixed
// pixels, amplitude), i.e. what `hybridmap simulate` spends per scan before writing files.
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <memory>
#include <vector>

#include "sim/scene.h"
#include "sim/simulation.h"

namespace hybridmap::sim {
namespace {

std::unique_ptr<Simulator> MakeSimulator(SensorType sensor, int threads) {
  absl::StatusOr<Scene> scene = LoadScene(HYBRIDMAP_LAB_SCENE);
  if (!scene.ok()) std::abort();
  SimulationOptions o;
  o.sensor = sensor;
  o.mode = sensor == SensorType::kLms200 ? RunMode::kStopAndScan : RunMode::kContinuous;
  o.stops = 10;
  o.frames = 300;
  o.num_threads = threads;
  absl::StatusOr<std::unique_ptr<Simulator>> sim = Simulator::Create(*scene, o);
  if (!sim.ok()) std::abort();
  return std::move(*sim);
}

// One iteration = the whole run (10 stops or 300 frames).
void RunAll(benchmark::State& state, SensorType sensor, bool measure) {
  std::unique_ptr<Simulator> sim = MakeSimulator(sensor, static_cast<int>(state.range(0)));
  std::vector<RayHit> hits;
  size_t rays = 0, points = 0;
  for (auto _ : state) {
    for (int i = 0; i < sim->num_scans(); ++i) {
      if (measure) {
        absl::StatusOr<SimulatedScan> scan = sim->Scan(i);
        if (!scan.ok()) std::abort();
        points += scan->cloud.size();
      } else if (!sim->CastScan(i, &hits).ok()) {
        std::abort();
      }
      rays += sim->sensor().directions().size();
    }
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(static_cast<int64_t>(rays));
  state.counters["scans"] = sim->num_scans();
  state.counters["rays_per_scan"] = static_cast<double>(sim->sensor().directions().size());
  if (measure)
    state.counters["points_per_scan"] =
        static_cast<double>(points) / (rays / sim->sensor().directions().size());
}

void BM_Lms200TenStops_Cast(benchmark::State& s) { RunAll(s, SensorType::kLms200, false); }
void BM_Lms200TenStops_Scan(benchmark::State& s) { RunAll(s, SensorType::kLms200, true); }
void BM_Sr4000ThreeHundredFrames_Cast(benchmark::State& s) {
  RunAll(s, SensorType::kSr4000, false);
}
void BM_Sr4000ThreeHundredFrames_Scan(benchmark::State& s) { RunAll(s, SensorType::kSr4000, true); }

// Argument: ray casting threads.
BENCHMARK(BM_Lms200TenStops_Cast)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_Lms200TenStops_Scan)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_Sr4000ThreeHundredFrames_Cast)
    ->Arg(1)
    ->Arg(2)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK(BM_Sr4000ThreeHundredFrames_Scan)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace hybridmap::sim

BENCHMARK_MAIN();
