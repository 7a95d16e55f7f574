// `hybridmap upload DIR`: a recorded run (scan files + poses.txt + extrinsic.txt) to one session.
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "cli/cli_common.h"
#include "cli/commands.h"
#include "cli/run_directory.h"
#include "client/client.h"
#include "client/scan_uploader.h"

namespace hybridmap::cli {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

// Progress: redraw the bar at most this often; without a TTY, one line this often.
inline constexpr std::chrono::milliseconds kBarRedrawPeriod{100};
inline constexpr std::chrono::milliseconds kPlainProgressPeriod{5'000};
inline constexpr int kBarWidth = 30;
// --quantization-bits: fewer bits are no scan (10 m over 2^7 = 8 cm steps) and dense frames
// encode to fewer bytes than the server accepts for their points (core::DracoDecodeLimits).
inline constexpr int kMinQuantizationBits = 8;
// --wait-registered: how often the session's trajectory is polled, and the default bound on the
// time without a newly registered (or unregistered) scan.
inline constexpr std::chrono::milliseconds kRegistrationPollPeriod{500};
inline constexpr int kDefaultRegistrationTimeoutS = static_cast<int>(
    std::chrono::duration_cast<std::chrono::seconds>(client::kDefaultRegistrationWait).count());

struct UploadArgs {
  std::string server;
  std::string map_id;
  std::string robot_id;
  std::string session_id;
  std::string sensor = "unspecified";
  int quantization_bits = core::DracoEncodeOptions{}.quantization_bits;
  int compression_level = core::DracoEncodeOptions{}.compression_level;
  bool preserve_order = false;
  bool create_map = false;
  bool wait_registered = false;
  bool no_laser = false;
  bool own_odom_frame = false;
  bool skip_bad = false;
  bool keep_outliers = false;
  int registration_timeout_s = kDefaultRegistrationTimeoutS;
  std::string directory;
};

// A bar redrawn in place on a TTY; periodic plain lines otherwise (CI logs).
class ProgressPrinter {
 public:
  ProgressPrinter() : tty_(isatty(STDERR_FILENO) == 1), start_(Clock::now()) {}

  void Update(const client::UploadProgress& p) {
    const auto now = Clock::now();
    const bool finished = p.done >= p.total;
    const auto period = tty_ ? kBarRedrawPeriod : kPlainProgressPeriod;
    if (!finished && now - last_print_ < period) return;
    if (finished && printed_final_) return;
    last_print_ = now;
    printed_final_ = finished;
    const double seconds = std::chrono::duration<double>(now - start_).count();
    const double rate = seconds > 0 ? static_cast<double>(p.bytes_sent) / seconds : 0.0;
    const std::string stats =
        absl::StrFormat("%d/%d scans  %s  %s/s%s", p.done, p.total, FormatBytes(p.bytes_sent),
                        FormatBytes(static_cast<uint64_t>(rate)),
                        p.retries > 0 ? absl::StrCat("  retries ", p.retries) : std::string());
    if (tty_) {
      const int filled = p.total == 0 ? kBarWidth : static_cast<int>(kBarWidth * p.done / p.total);
      std::fprintf(stderr, "\r[%s%s] %s\x1b[K%s", std::string(filled, '#').c_str(),
                   std::string(kBarWidth - filled, '.').c_str(), stats.c_str(),
                   finished ? "\n" : "");
    } else {
      std::fprintf(stderr, "progress: %s\n", stats.c_str());
    }
    std::fflush(stderr);
  }

  // Ends a half-drawn bar line before other output.
  void Finish() {
    if (tty_ && !printed_final_ && last_print_ != Clock::time_point()) std::fputc('\n', stderr);
  }

 private:
  const bool tty_;
  const Clock::time_point start_;
  Clock::time_point last_print_;
  bool printed_final_ = false;
};

// Polls the session's trajectory until none of its scans is pending. Registration acks of this
// run arrive on the upload stream; scans stored by earlier runs (or on a stream that broke) only
// show in the map. Fails with DEADLINE_EXCEEDED after `timeout` without a newly decided scan.
// `held`: HELD acks of this run (own_odom_frame: not merged until the session is localised). When
// the scans still pending are no more than those and stay so for kHeldSettlePolls polls, they
// wait for a later scan of the session to localise it: said so, and done.
void WaitRegistered(client::Client& client, const UploadArgs& args, size_t held,
                    const std::string& last_held_reason) {
  constexpr int kHeldSettlePolls = 4;
  int held_polls = 0;
  const auto timeout = std::chrono::seconds(args.registration_timeout_s);
  const bool tty = isatty(STDERR_FILENO) == 1;
  size_t last_pending = SIZE_MAX;
  auto last_change = Clock::now();
  auto last_print = Clock::time_point();
  while (true) {
    absl::StatusOr<client::Trajectory> trajectory =
        client.GetTrajectory({args.map_id, args.session_id, "", 0});
    if (!trajectory.ok()) Fail(trajectory.status(), kExitFailure);
    size_t registered = 0, unregistered = 0, pending = 0, laser = 0;
    for (const client::TrajectoryPose& pose : trajectory->poses) {
      if (pose.sensor_kind == client::SensorKind::kLidar2dPlanar) ++laser;
      if (pose.state == client::ScanState::kRegistered)
        ++registered;
      else if (pose.state == client::ScanState::kUnregistered)
        ++unregistered;
      else
        ++pending;
    }
    const auto now = Clock::now();
    if (pending != last_pending) {
      last_pending = pending;
      last_change = now;
    }
    const std::string line =
        absl::StrFormat("registration: %d registered, %d unregistered, %d pending (version %d)",
                        registered, unregistered, pending, trajectory->version);
    if (pending == 0) {
      if (tty) std::fprintf(stderr, "\r\x1b[K");
      std::cout << absl::StrFormat(
          "registered: %d, unregistered: %d of %d scans%s in session %s (map version %d)\n",
          registered, unregistered, trajectory->poses.size(),
          laser > 0 ? absl::StrCat(" (", laser, " planar-laser)") : std::string(), args.session_id,
          trajectory->version);
      return;
    }
    // Held, not merely not yet released: no scan of the session is registered (once one is, the
    // session is localised and its held scans are being registered).
    held_polls = pending > 0 && pending <= held && registered == 0 ? held_polls + 1 : 0;
    if (held_polls >= kHeldSettlePolls) {
      if (tty) std::fprintf(stderr, "\r\x1b[K");
      std::cout << absl::StrFormat(
          "registered: %d, unregistered: %d, held: %d of %d scans in session %s (map version %d)\n"
          "  held: the server has not localised the session in the map yet (no unique place "
          "found); they are merged when a later scan of the session localises it, or when the map "
          "has grown where the robot was (other robots mapping there)\n%s",
          registered, unregistered, pending, trajectory->poses.size(), args.session_id,
          trajectory->version,
          last_held_reason.empty()
              ? ""
              : absl::StrCat("  the last held scan: ", last_held_reason, "\n"));
      return;
    }
    if (now - last_change >= timeout) {
      if (tty) std::fputc('\n', stderr);
      Fail(absl::DeadlineExceededError(
               absl::StrCat(pending, " scans of session ", args.session_id, " still pending after ",
                            args.registration_timeout_s, " s without a newly registered scan (",
                            registered, " registered, ", unregistered, " unregistered)")),
           kExitFailure);
    }
    if (now - last_print >= (tty ? kBarRedrawPeriod : kPlainProgressPeriod)) {
      last_print = now;
      if (tty) {
        std::fprintf(stderr, "\r%s\x1b[K", line.c_str());
      } else {
        std::fprintf(stderr, "%s\n", line.c_str());
      }
      std::fflush(stderr);
    }
    std::this_thread::sleep_for(kRegistrationPollPeriod);
  }
}

std::string RunName(const std::string& directory) {
  fs::path path = fs::absolute(directory).lexically_normal();
  if (path.filename().empty()) path = path.parent_path();
  return path.filename().string();
}

void CheckOrExit(const absl::Status& status) {
  if (!status.ok()) Fail(status, kExitBadArguments);
}

// A simulated run's simulation.json (`hybridmap simulate`); an empty object when there is none.
nlohmann::json SimulationOf(const std::string& directory) {
  std::ifstream in(fs::path(directory) / "simulation.json");
  if (!in) return nlohmann::json::object();
  nlohmann::json json = nlohmann::json::parse(in, nullptr, /*allow_exceptions=*/false);
  return json.is_object() ? json : nlohmann::json::object();
}

// What a simulated run says of itself, unless the command line said it: the frame of its
// poses.txt ("odom_frame": "own", `--odom-origin own`) and its sensor ("sensor": "sr4000" /
// "lms200"). Without the sensor its scans went up as unspecified and the server registered an
// SR4000 camera's frames with the stop-and-scan scanner's options (every own-frame fleet run
// before this did).
void ApplyWhatTheRunSays(UploadArgs* args) {
  const nlohmann::json simulation = SimulationOf(args->directory);
  if (!args->own_odom_frame && simulation.value("odom_frame", "") == "own") {
    args->own_odom_frame = true;
    std::cout << args->directory
              << ": simulation.json says the odometry is in the robot's own frame: uploading "
                 "with --own-odom-frame\n";
  }
  const std::string sensor = simulation.value("sensor", "");
  if (args->sensor == "unspecified" && SensorNames().count(sensor) > 0) {
    args->sensor = sensor;
    std::cout << args->directory << ": simulation.json says the sensor is " << sensor
              << ": uploading with --sensor " << sensor << "\n";
  }
}

// What the client did to or left out of the run's scans: stray points removed, bad scans skipped.
void PrintInputReport(const client::UploadSummary& s) {
  if (s.outlier_points > 0) {
    std::cout << absl::StrFormat(
        "  removed %d stray points from %d scans before quantising them (up to %.0f m outside the "
        "rest of their scan; --keep-outliers keeps them)\n",
        s.outlier_points, s.scans_with_outliers, s.farthest_outlier_m);
  }
  if (s.bad_scans.empty()) return;
  std::cout << absl::StrFormat("  left out %d bad scans (--skip-bad), never sent:\n",
                               s.bad_scans.size());
  for (const client::BadScan& bad : s.bad_scans) std::cout << "    " << bad.reason << "\n";
}

void Upload(UploadArgs args) {
  CheckOrExit(CheckId("map id", args.map_id, false));
  CheckOrExit(CheckId("robot id", args.robot_id, false));
  if (args.session_id.empty())
    args.session_id = client::MakeSessionId(args.robot_id, RunName(args.directory));
  CheckOrExit(CheckId("session id", args.session_id, true));

  // Everything local is checked before anything is sent.
  absl::StatusOr<RunDirectory> run = ReadRunDirectory(args.directory, args.no_laser);
  CheckOrExit(run.status());
  absl::StatusOr<std::string> fingerprint = RunFingerprint(*run);
  CheckOrExit(fingerprint.status());
  ApplyWhatTheRunSays(&args);
  std::cout << (run->laser_scans > 0
                    ? absl::StrFormat("%s: %d scans + %d planar-laser scans (%s/)\n",
                                      args.directory, run->main_scans, run->laser_scans,
                                      kLaserSubdirectory)
                    : absl::StrFormat("%s: %d scans\n", args.directory, run->main_scans));

  client::Client client(client::CreateChannel(args.server));
  if (args.create_map) {
    absl::StatusOr<client::MapSummary> created = client.CreateMap(args.map_id, "");
    if (created.ok()) {
      spdlog::info("created map {}", args.map_id);
    } else if (created.status().code() != absl::StatusCode::kAlreadyExists) {
      Fail(created.status(), kExitFailure);
    }
  }

  client::UploadOptions options;
  options.encode.quantization_bits = args.quantization_bits;
  options.encode.compression_level = args.compression_level;
  options.encode.preserve_order = args.preserve_order;
  options.sensor_kind = SensorNames().at(args.sensor);
  options.wait_for_registration = args.wait_registered;
  options.skip_bad_scans = args.skip_bad;
  options.remove_outliers = !args.keep_outliers;
  auto printer = std::make_shared<ProgressPrinter>();
  options.on_progress = [printer](const client::UploadProgress& p) { printer->Update(p); };

  spdlog::debug("uploading {} scans from {} to map {} as session {} on {}", run->entries.size(),
                args.directory, args.map_id, args.session_id, args.server);
  RunDirectorySource source(*std::move(run));
  client::ScanUploader uploader(
      client, {args.map_id, args.robot_id, args.session_id, args.own_odom_frame, *fingerprint},
      options);
  const client::UploadResult result = uploader.Run(source);
  printer->Finish();

  const client::UploadSummary& s = result.summary;
  std::cout << absl::StrFormat(
      "%s: %d/%d scans stored in map %s, session %s\n"
      "  sent %d (%s), duplicates %d, resumed from seq %d (%d skipped), retries %d\n",
      result.status.ok() && s.complete() ? "done" : "incomplete", s.acked + s.skipped_by_resume,
      s.total, args.map_id, args.session_id, s.scans_sent, FormatBytes(s.bytes_sent), s.duplicates,
      s.resumed_from_seq, s.skipped_by_resume, s.retries);
  PrintInputReport(s);
  if (!result.status.ok()) Fail(result.status, result.bad_input ? kExitBadArguments : kExitFailure);
  if (!s.complete()) {
    Fail(absl::InternalError("not every scan was acknowledged"), kExitFailure);
  }
  if (!args.wait_registered) return;
  std::cout << absl::StrFormat(
      "  registration acks on the stream: %d registered, %d unregistered, %d held\n", s.registered,
      s.unregistered, s.held);
  WaitRegistered(client, args, s.held, s.last_held_reason);
}

}  // namespace

void AddUploadCommand(CLI::App& app) {
  auto args = std::make_shared<UploadArgs>();
  CLI::App* upload = app.add_subcommand(
      "upload",
      "upload a recorded run: DIR holds one .pcd/.ply per scan (file-name order), poses.txt "
      "(TUM, one odometry pose map<-base per scan) and optionally extrinsic.txt (base<-sensor); "
      "a planar laser's run in DIR/laser/ (same layout, extrinsic.txt required) is uploaded in "
      "the same session, interleaved by time stamp");
  AddServerOption(*upload, &args->server);
  upload->add_option("--map", args->map_id, "map id")->required();
  upload->add_option("--robot", args->robot_id, "robot id: 1..64 of [A-Za-z0-9_.-]")->required();
  upload->add_option("--session", args->session_id,
                     "session id (default: <robot>.<basename of DIR>, so a re-run resumes; a "
                     "session holding another recording than DIR's is refused, never skipped)");
  upload
      ->add_option("--sensor", args->sensor,
                   "sensor kind of DIR's scans (a simulated run's simulation.json names it)")
      ->check(CLI::IsMember(SensorNameList()))
      ->capture_default_str();
  upload
      ->add_option("--quantization-bits", args->quantization_bits,
                   "Draco position quantisation bits (below 8 a 10 m frame is 4 cm steps, and "
                   "the server refuses such payloads as implausible)")
      ->check(CLI::Range(kMinQuantizationBits, 30))
      ->capture_default_str();
  upload
      ->add_option("--compression-level", args->compression_level,
                   "Draco compression level, 0 fastest .. 10 smallest")
      ->check(CLI::Range(0, 10))
      ->capture_default_str();
  upload->add_flag("--preserve-order", args->preserve_order,
                   "keep the point order (sequential Draco coding, for organised clouds)");
  upload->add_flag("--create-map", args->create_map, "create the map first if it does not exist");
  upload->add_flag("--no-laser", args->no_laser,
                   "ignore DIR/laser/ (a planar laser's run, uploaded interleaved by default)");
  upload->add_flag("--own-odom-frame", args->own_odom_frame,
                   "poses.txt is odometry in the robot's own frame (e.g. from where it booted), "
                   "not map poses: the server localises the session in the map before merging "
                   "its scans (held until then); implied by a simulated run's simulation.json "
                   "\"odom_frame\": \"own\"");
  upload->add_flag("--skip-bad", args->skip_bad,
                   "leave out a scan that cannot be read or sent (its seq is never sent) instead "
                   "of stopping at it; the scans left out are listed at the end");
  upload->add_flag("--keep-outliers", args->keep_outliers,
                   "send every point: by default a scan's few stray points far outside the rest "
                   "(which would stretch its quantisation grid) are removed first, and counted");
  upload->add_flag("--wait-registered", args->wait_registered,
                   "return only when every scan of the session is registered or marked "
                   "unregistered; print how many of each");
  upload
      ->add_option("--registration-timeout", args->registration_timeout_s,
                   "with --wait-registered: give up after this many seconds without a newly "
                   "registered scan")
      ->check(CLI::Range(1, 86400))
      ->capture_default_str();
  upload->add_option("dir", args->directory, "run directory")->required();
  upload->callback([args] { Upload(*args); });
}

}  // namespace hybridmap::cli
