#!/usr/bin/python3
"""The benchmark report: reads bench/results/*.json (schema "hybridmap-bench/1", written by the
bench programs' --json option, see bench/bench_json.h) and writes docs/BENCHMARKS.md with its PNG
plots (matplotlib from Debian's python3-matplotlib, for /usr/bin/python3). Run by scripts/bench.

  bench_report.py machine --out FILE [--build-dir DIR] [--variant full|quick] [--root DIR]
      the run's machine.json: CPU model, cores, memory, OS, date, commit, build type, load
  bench_report.py gbench IN OUT
      Google Benchmark's --benchmark_out JSON of raycast_bench in this schema (2 threads beside 1)
  bench_report.py report --results DIR --out FILE --plots DIR [--elapsed-s N]
      the report; exits 1 with a message naming the file and the field on a malformed result

Every figure is the median over its runs of ours and of its baseline, measured side by side in
the same run; its ratio is the median of the per-run ratios, oriented so that > 1 means ours is
better (higher throughput, lower time).
"""

import argparse
import datetime
import glob
import json
import math
import os
import platform
import statistics
import subprocess
import sys

SCHEMA = "hybridmap-bench/1"
# The report's sections in this order; benches not listed follow in name order.
ORDER = ["registration", "hybrid", "queries", "ingest", "ingest_hybrid_pass", "raycast"]
MAX_PNG_BYTES = 100 * 1024


class Malformed(Exception):
    """A result file that does not follow the schema."""


# --- machine.json ---------------------------------------------------------------------------------

def read_first(path, prefix):
    try:
        with open(path) as f:
            for line in f:
                if line.startswith(prefix):
                    return line.split(":", 1)[1].strip() if ":" in line else line.strip()
    except OSError:
        pass
    return ""


def cmake_cache(build_dir, key):
    try:
        with open(os.path.join(build_dir, "CMakeCache.txt")) as f:
            for line in f:
                if line.startswith(key + ":"):
                    return line.split("=", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def git(root, *args):
    try:
        return subprocess.run(["git", "-C", root] + list(args), capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ""


def machine(args):
    mem_kb = read_first("/proc/meminfo", "MemTotal").split()
    os_name = read_first("/etc/os-release", "PRETTY_NAME=").replace("PRETTY_NAME=", "")
    commit = git(args.root, "rev-parse", "--short=10", "HEAD") or "unknown"
    dirty = bool(git(args.root, "status", "--porcelain", "--untracked-files=no"))
    info = {
        "cpu_model": read_first("/proc/cpuinfo", "model name") or platform.processor(),
        "cores": os.cpu_count(),
        "memory_gib": round(int(mem_kb[0]) / 2**20, 1) if mem_kb else None,
        "os": os_name.strip('"') or platform.platform(),
        "kernel": platform.release(),
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "commit": commit + (" (with uncommitted changes)" if dirty else ""),
        "commit_subject": git(args.root, "log", "-1", "--format=%s"),
        "build_type": cmake_cache(args.build_dir, "CMAKE_BUILD_TYPE"),
        "compiler": cmake_cache(args.build_dir, "CMAKE_CXX_COMPILER"),
        "load_average": list(os.getloadavg()),
        "variant": args.variant,
    }
    with open(args.out, "w") as f:
        json.dump(info, f, indent=1)
        f.write("\n")
    return 0


# --- Google Benchmark -> schema ---------------------------------------------------------------------

def gbench(args):
    with open(args.input) as f:
        data = json.load(f)
    rays = {}  # (family, threads) -> items/s per repetition
    for b in data.get("benchmarks", []):
        if b.get("run_type", "iteration") != "iteration":
            continue
        family, _, threads = b["run_name"].partition("/")
        rays.setdefault((family, threads.split("/")[0]), []).append(b["items_per_second"] / 1e6)
    figures = []
    for (family, threads), ours in sorted(rays.items()):
        if threads == "2" and (family, "1") in rays:
            figures.append({"name": family.replace("BM_", "") + ": rays/s on 2 threads",
                            "unit": "M rays/s", "better": "higher", "ours": ours,
                            "baseline_name": "the same casts on 1 thread",
                            "baseline": rays[(family, "1")]})
    runs = max((len(v) for v in rays.values()), default=0)
    result = {"schema": SCHEMA, "bench": "raycast", "title": "Ray casting (Embree) of the simulator",
              "command": data.get("context", {}).get("executable", "raycast_bench"),
              "work": "lab scene: 10 LMS200 stops, 300 SR4000 frames", "runs": runs,
              "figures": figures, "plots": []}
    with open(args.output, "w") as f:
        json.dump(result, f, indent=1)
        f.write("\n")
    return 0


# --- reading and checking the results ---------------------------------------------------------------

def need(obj, key, kind, where):
    if not isinstance(obj, dict) or key not in obj:
        raise Malformed(f"{where}: missing \"{key}\"")
    value = obj[key]
    if kind is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    else:
        ok = isinstance(value, kind)
    if not ok:
        raise Malformed(f"{where}: \"{key}\" is not {'a number' if kind is float else kind.__name__}")
    return value


def numbers(obj, key, where, allow_null=False):
    values = need(obj, key, list, where)
    for i, v in enumerate(values):
        if v is None and allow_null:
            continue
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            raise Malformed(f"{where}: {key}[{i}] is not a finite number ({v!r})")
    return values


def check_figure(fig, where):
    name = need(fig, "name", str, where)
    where = f"{where} \"{name}\""
    need(fig, "unit", str, where)
    need(fig, "baseline_name", str, where)
    if need(fig, "better", str, where) not in ("higher", "lower"):
        raise Malformed(f"{where}: \"better\" must be \"higher\" or \"lower\"")
    ours, base = numbers(fig, "ours", where), numbers(fig, "baseline", where)
    if not ours or len(ours) != len(base):
        raise Malformed(f"{where}: \"ours\" and \"baseline\" must hold one value per run each "
                        f"({len(ours)} and {len(base)})")


def check_plot(plot, where):
    pid = need(plot, "id", str, where)
    where = f"{where} \"{pid}\""
    for key in ("title", "x_label", "y_label"):
        need(plot, key, str, where)
    for i, line in enumerate(need(plot, "lines", list, where)):
        lw = f"{where} line {i}"
        x = numbers(line, "x", lw)
        need(line, "label", str, lw)
        for r, run in enumerate(need(line, "y_runs", list, lw)):
            if not isinstance(run, list) or len(run) != len(x):
                raise Malformed(f"{lw}: y_runs[{r}] must hold one value per x ({len(x)})")
            numbers({"y": run}, "y", f"{lw} y_runs[{r}]", allow_null=True)


def load_result(path):
    try:
        with open(path) as f:
            data = json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        raise Malformed(f"{path}: not readable JSON: {e}") from e
    if not isinstance(data, dict) or data.get("schema") != SCHEMA:
        raise Malformed(f"{path}: \"schema\" is not \"{SCHEMA}\"")
    for key, kind in (("bench", str), ("title", str), ("command", str), ("work", str),
                      ("runs", int), ("figures", list), ("plots", list)):
        need(data, key, kind, path)
    for i, fig in enumerate(data["figures"]):
        check_figure(fig, f"{path}: figure {i}")
    for i, plot in enumerate(data["plots"]):
        check_plot(plot, f"{path}: plot {i}")
    return data


def load_results(results_dir):
    paths = sorted(p for p in glob.glob(os.path.join(results_dir, "*.json"))
                   if os.path.basename(p) != "machine.json")
    if not paths:
        raise Malformed(f"{results_dir}: no result files (*.json)")
    results = [load_result(p) for p in paths]
    rank = {b: i for i, b in enumerate(ORDER)}
    return sorted(results, key=lambda r: (rank.get(r["bench"], len(ORDER)), r["bench"]))


# --- the report -----------------------------------------------------------------------------------

def fmt(value):
    if value == 0:
        return "0"
    digits = max(0, 3 - int(math.floor(math.log10(abs(value)))) - 1)
    return f"{value:,.{min(digits, 4)}f}".replace(",", " ")


def spread(values):
    med = statistics.median(values)
    if len(values) == 1:
        return fmt(med)
    return f"{fmt(med)} ({fmt(min(values))}–{fmt(max(values))})"


def ratio(fig):
    """Median of the per-run ratios, > 1 when ours is better; None when no run gives one."""
    ratios = []
    for ours, base in zip(fig["ours"], fig["baseline"]):
        if ours <= 0 or base <= 0:
            continue
        ratios.append(ours / base if fig["better"] == "higher" else base / ours)
    return statistics.median(ratios) if ratios else None


def figure_rows(result):
    rows = ["| figure | ours | baseline (same run) | ratio | runs |",
            "|---|---|---|---|---|"]
    for fig in result["figures"]:
        r = ratio(fig)
        better = "higher is better" if fig["better"] == "higher" else "lower is better"
        rows.append(f"| {fig['name']} ({fig['unit']}, {better}) | {spread(fig['ours'])} | "
                    f"{spread(fig['baseline'])}: {fig['baseline_name']} | "
                    f"{'–' if r is None else f'**{r:.2f}×**'} | {len(fig['ours'])} |")
    return rows


def running_median(values, window):
    if window <= 1:
        return values
    half = window // 2
    out = []
    for i in range(len(values)):
        part = [v for v in values[max(0, i - half):i + half + 1] if v is not None]
        out.append(statistics.median(part) if part else None)
    return out


def draw(plot, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker
    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=80)
    for line in plot["lines"]:
        ys = []
        for i in range(len(line["x"])):
            col = [run[i] for run in line["y_runs"] if run[i] is not None]
            ys.append(statistics.median(col) if col else None)
        ys = running_median(ys, int(plot.get("smooth", 1)))
        pts = [(x, y) for x, y in zip(line["x"], ys) if y is not None and y > 0]
        marker = "o" if len(pts) <= 12 else None
        ax.plot([p[0] for p in pts], [p[1] for p in pts], marker=marker, markersize=4,
                linewidth=1.5, label=line["label"])
    if plot.get("log_x"):
        ax.set_xscale("log", base=2)
        ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    if plot.get("log_y"):
        ax.set_yscale("log")
    ax.set_title(plot["title"], fontsize=9)
    ax.set_xlabel(plot["x_label"], fontsize=8)
    ax.set_ylabel(plot["y_label"], fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(True, which="major", linewidth=0.4, alpha=0.6)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, format="png", dpi=80)
    plt.close(fig)
    if os.path.getsize(path) > MAX_PNG_BYTES:
        print(f"bench_report: {path} is {os.path.getsize(path)} bytes (> {MAX_PNG_BYTES})",
              file=sys.stderr)


def header(info, elapsed_s):
    quick = info.get("variant") == "quick"
    lines = ["# Benchmarks", "",
             "Generated by `make bench-quick`: **the quick variant** — the same report on smaller "
             "work (fewer scans, a smaller map, shorter query runs), for a quick look; its figures "
             "are not those of `make bench`." if quick else
             "Generated by `make bench` (the full variant; `make bench-quick` is the quick one).",
             "Do not edit: `scripts/bench` rewrites this file and `docs/benchmarks/*.png` from "
             "`bench/results/*.json` (`tools/bench_report.py`).", "",
             f"- **date**: {info.get('date', '?')}",
             f"- **commit**: `{info.get('commit', '?')}` {info.get('commit_subject', '')}".rstrip(),
             f"- **build type**: {info.get('build_type', '?')} ({info.get('compiler', '?')})",
             f"- **machine**: {info.get('cpu_model', '?')}, {info.get('cores', '?')} cores, "
             f"{info.get('memory_gib', '?')} GiB memory, {info.get('os', '?')} "
             f"(kernel {info.get('kernel', '?')})"]
    load = info.get("load_average")
    if load:
        lines.append("- **load average at the start**: " + " / ".join(f"{v:.2f}" for v in load) +
                     " (1 / 5 / 15 min; the machine is shared, so timings are upper bounds)")
    if elapsed_s is not None:
        lines.append(f"- **took**: {elapsed_s / 60:.1f} min")
    lines += ["",
              "Each figure is ours beside its baseline, both measured in the same run on the same "
              "data, once per run; the table gives the median over the runs (min–max in "
              "brackets) and the **ratio**: the median of the per-run ratios, oriented so that "
              "> 1 means ours is better (ours / baseline for rates, baseline / ours for times and "
              "errors).", ""]
    return lines


def report(args):
    try:
        results = load_results(args.results)
    except Malformed as e:
        print(f"bench_report: malformed result: {e}", file=sys.stderr)
        return 1
    info = {}
    machine_path = os.path.join(args.results, "machine.json")
    if os.path.exists(machine_path):
        with open(machine_path) as f:
            info = json.load(f)
    os.makedirs(args.plots, exist_ok=True)
    for old in glob.glob(os.path.join(args.plots, "*.png")):
        os.remove(old)
    md_dir = os.path.dirname(os.path.abspath(args.out))
    lines = header(info, args.elapsed_s)
    for result in results:
        lines += [f"## {result['title']}", "",
                  f"Work: {result['work']}. Runs: {result['runs']}. "
                  f"Command: `{result['command']}`.", ""]
        lines += figure_rows(result) + [""]
        for plot in result["plots"]:
            png = os.path.join(args.plots, plot["id"] + ".png")
            draw(plot, png)
            rel = os.path.relpath(os.path.abspath(png), md_dir)
            lines += [f"![{plot['title']}]({rel})", ""]
    with open(args.out, "w") as f:
        f.write("\n".join(lines).rstrip() + "\n")
    print(f"bench_report: wrote {args.out} ({len(results)} benches) and its plots in {args.plots}")
    return 0


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    m = sub.add_parser("machine")
    m.add_argument("--out", required=True)
    m.add_argument("--build-dir", default="build")
    m.add_argument("--variant", choices=["full", "quick"], default="full")
    m.add_argument("--root", default=os.getcwd())
    g = sub.add_parser("gbench")
    g.add_argument("input")
    g.add_argument("output")
    r = sub.add_parser("report")
    r.add_argument("--results", required=True)
    r.add_argument("--out", required=True)
    r.add_argument("--plots", required=True)
    r.add_argument("--elapsed-s", type=float)
    args = parser.parse_args()
    return {"machine": machine, "gbench": gbench, "report": report}[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
