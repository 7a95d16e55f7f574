// The machine-readable result of one benchmark program (`--json FILE`): what
// tools/bench_report.py reads from bench/results/*.json to write docs/BENCHMARKS.md and its plots.
//
// Schema "hybridmap-bench/1":
//   {"schema", "bench", "title", "command", "work", "runs",
//    "figures": [{"name", "unit", "better": "higher"|"lower", "ours": [per run],
//                 "baseline_name", "baseline": [per run, paired with "ours" by index]}],
//    "plots": [{"id", "title", "x_label", "y_label", "log_x", "log_y", "smooth",
//               "lines": [{"label", "x": [...], "y_runs": [[y per x] per run]}]}]}
// The report takes medians over the runs itself; a figure's ratio is the median of the per-run
// ratios (ours and its baseline measured side by side in each run).
#ifndef HYBRIDMAP_BENCH_BENCH_JSON_H_
#define HYBRIDMAP_BENCH_BENCH_JSON_H_

#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

namespace hybridmap::bench {

struct PlotAxes {
  std::string title;
  std::string x_label;
  std::string y_label;
  bool log_x = false;
  bool log_y = false;
  int smooth = 1;  // the report draws a running median over this many points
};

class JsonReport {
 public:
  JsonReport(const std::string& bench, const std::string& title, int argc, char** argv) {
    std::string command;
    for (int i = 0; i < argc; ++i) command += (i ? " " : "") + std::string(argv[i]);
    json_ = {{"schema", "hybridmap-bench/1"},
             {"bench", bench},
             {"title", title},
             {"command", command},
             {"work", ""},
             {"runs", 1},
             {"figures", nlohmann::json::array()},
             {"plots", nlohmann::json::array()}};
  }

  void SetWork(const std::string& work) { json_["work"] = work; }
  void SetRuns(int runs) { json_["runs"] = runs; }

  // One figure of ours beside its baseline, one value per run of each (paired by index).
  void AddFigure(const std::string& name, const std::string& unit, bool higher_is_better,
                 const std::vector<double>& ours, const std::string& baseline_name,
                 const std::vector<double>& baseline) {
    json_["figures"].push_back({{"name", name},
                                {"unit", unit},
                                {"better", higher_is_better ? "higher" : "lower"},
                                {"ours", ours},
                                {"baseline_name", baseline_name},
                                {"baseline", baseline}});
  }

  // A plot, once per id; lines are added to it by AddLine.
  void AddPlot(const std::string& id, const PlotAxes& axes) {
    json_["plots"].push_back({{"id", id},
                              {"title", axes.title},
                              {"x_label", axes.x_label},
                              {"y_label", axes.y_label},
                              {"log_x", axes.log_x},
                              {"log_y", axes.log_y},
                              {"smooth", axes.smooth},
                              {"lines", nlohmann::json::array()}});
  }

  // A line of plot `id`: `y_runs[r][i]` is run r's value at x[i].
  void AddLine(const std::string& id, const std::string& label, const std::vector<double>& x,
               const std::vector<std::vector<double>>& y_runs) {
    for (nlohmann::json& plot : json_["plots"]) {
      if (plot["id"] == id)
        plot["lines"].push_back({{"label", label}, {"x", x}, {"y_runs", y_runs}});
    }
  }

  // Writes the file (nothing when `path` is empty); false, with a message, when it cannot.
  bool Write(const std::string& path) const {
    if (path.empty()) return true;
    std::ofstream out(path);
    out << json_.dump(1) << "\n";
    if (!out) std::fprintf(stderr, "cannot write %s\n", path.c_str());
    return static_cast<bool>(out);
  }

 private:
  nlohmann::json json_;
};

}  // namespace hybridmap::bench

#endif  // HYBRIDMAP_BENCH_BENCH_JSON_H_
