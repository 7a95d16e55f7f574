// What every `hybridmap` command shares: exit codes, the --server option, error reporting.
#ifndef HYBRIDMAP_CLI_CLI_COMMON_H_
#define HYBRIDMAP_CLI_CLI_COMMON_H_

#include <CLI/CLI.hpp>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "client/client.h"

namespace hybridmap::cli {

inline constexpr int kExitOk = 0;
// The server answered with an error (or could not be reached), or an upload is incomplete.
inline constexpr int kExitFailure = 1;
// Bad command line or bad local input (files, ids) — nothing was sent.
inline constexpr int kExitBadArguments = 2;

// Ends the running command with `code` (throws CLI::RuntimeError, which RunApp turns into the
// process exit status).
[[noreturn]] void ExitWith(int code);
// Prints `error: <context>: <message> (<CODE>)` to stderr and ends with `code`.
[[noreturn]] void Fail(const absl::Status& status, int code);

// Adds --server, defaulting to $HYBRIDMAP_SERVER, else 127.0.0.1:50051.
void AddServerOption(CLI::App& command, std::string* server);

// Parses and runs the app; returns the process exit status (CLI11 usage errors: 2, help: 0).
int RunApp(CLI::App& app, int argc, char** argv);

// Ids per the API: 1..64 of [A-Za-z0-9_.-] (map, robot); 1..128 of [A-Za-z0-9_.:/-] (session).
absl::Status CheckId(absl::string_view what, absl::string_view id, bool session);

// Exactly `n` finite comma-separated numbers of `text` into `out` (spaces around them allowed).
bool ParseNumbers(const std::string& text, size_t n, double* out);

// --bbox "minx,miny,minz,maxx,maxy,maxz" in metres, finite, min <= max. INVALID_ARGUMENT.
absl::StatusOr<client::BoundingBox> ParseBox(const std::string& text);

// --sensor names: "lms200" (rotating 2D lidar), "sr4000" (ToF camera), "lidar3d", "depth",
// "planar-laser" (a fixed horizontal 2D scanner, the pose source), "unspecified".
const std::map<std::string, client::SensorKind>& SensorNames();
// The names above, for CLI::IsMember.
std::vector<std::string> SensorNameList();

// "12.3 MiB"
std::string FormatBytes(uint64_t bytes);
// "2024-05-01T12:00:00.123Z" (UTC) from ns since the epoch.
std::string FormatTimeNs(int64_t ns);

}  // namespace hybridmap::cli

#endif  // HYBRIDMAP_CLI_CLI_COMMON_H_
