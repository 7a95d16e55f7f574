#include "cli/cli_common.h"

#include <cmath>
#include <ctime>
#include <exception>
#include <iostream>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "client/client.h"

namespace hybridmap::cli {

bool ParseNumbers(const std::string& text, size_t n, double* out) {
  const std::vector<std::string> parts = absl::StrSplit(text, ',');
  if (parts.size() != n) return false;
  for (size_t i = 0; i < n; ++i) {
    if (!absl::SimpleAtod(absl::StripAsciiWhitespace(parts[i]), &out[i]) ||
        !std::isfinite(out[i])) {
      return false;
    }
  }
  return true;
}

absl::StatusOr<client::BoundingBox> ParseBox(const std::string& text) {
  double v[6];
  if (!ParseNumbers(text, 6, v)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--bbox '", text, "' must be six finite numbers minx,miny,minz,maxx,maxy,maxz (metres)"));
  }
  client::BoundingBox box;
  box.min = Eigen::Vector3d(v[0], v[1], v[2]);
  box.max = Eigen::Vector3d(v[3], v[4], v[5]);
  if ((box.min.array() > box.max.array()).any()) {
    return absl::InvalidArgumentError(absl::StrCat("--bbox '", text, "' is inverted (min > max)"));
  }
  return box;
}

const std::map<std::string, client::SensorKind>& SensorNames() {
  static const auto* const kNames = new std::map<std::string, client::SensorKind>{
      {"unspecified", client::SensorKind::kUnspecified},
      {"lms200", client::SensorKind::kLidar2dRotating},
      {"sr4000", client::SensorKind::kTofCamera},
      {"lidar3d", client::SensorKind::kLidar3d},
      {"depth", client::SensorKind::kDepthCamera},
      {"planar-laser", client::SensorKind::kLidar2dPlanar}};
  return *kNames;
}

std::vector<std::string> SensorNameList() {
  std::vector<std::string> names;
  for (const auto& [name, kind] : SensorNames()) names.push_back(name);
  return names;
}

void ExitWith(int code) { throw CLI::RuntimeError(code); }

void Fail(const absl::Status& status, int code) {
  std::cerr << "error: " << status.message() << " (" << absl::StatusCodeToString(status.code())
            << ")\n";
  ExitWith(code);
}

void AddServerOption(CLI::App& command, std::string* server) {
  *server = client::DefaultServerAddress();
  command
      .add_option(
          "--server", *server,
          absl::StrCat("hybridmapd address host:port (default: $", client::kServerAddressEnvVar,
                       ", else ", client::kDefaultServerAddress, ")"))
      ->capture_default_str();
}

int RunApp(CLI::App& app, int argc, char** argv) {
  try {
    app.parse(argc, argv);
  } catch (const CLI::RuntimeError& e) {
    // Fail() printed its message before throwing the bare error; commands of other folders (sim/)
    // throw theirs with the message, printed here: no failure ends without saying why.
    if (e.what() != std::string(CLI::RuntimeError().what())) {
      std::cerr << "error: " << e.what() << "\n";
    }
    return e.get_exit_code();
  } catch (const CLI::ParseError& e) {
    // "A subcommand is required" hides what was typed: name the words not understood.
    if (!app.remaining().empty() && app.get_subcommands().empty()) {
      std::cerr << "error: unknown command '" << app.remaining().front() << "'\n";
    }
    const int code = app.exit(e);
    return code == 0 ? kExitOk : kExitBadArguments;
  } catch (const std::exception& e) {
    // Anything a command did not turn into a status (a file system or JSON error) still says what.
    std::cerr << "error: " << e.what() << "\n";
    return kExitFailure;
  }
  return kExitOk;
}

absl::Status CheckId(absl::string_view what, absl::string_view id, bool session) {
  const size_t max_length = session ? 128 : 64;
  if (id.empty() || id.size() > max_length) {
    return absl::InvalidArgumentError(
        absl::StrCat(what, " '", id, "' must be 1..", max_length, " characters"));
  }
  for (char c : id) {
    const bool ok = (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') ||
                    c == '_' || c == '.' || c == '-' || (session && (c == ':' || c == '/'));
    if (!ok) {
      return absl::InvalidArgumentError(absl::StrCat(
          what, " '", id, "' may only contain ", session ? "[A-Za-z0-9_.:/-]" : "[A-Za-z0-9_.-]"));
    }
  }
  return absl::OkStatus();
}

std::string FormatBytes(uint64_t bytes) {
  constexpr const char* kUnits[] = {"B", "KiB", "MiB", "GiB", "TiB"};
  double value = static_cast<double>(bytes);
  size_t unit = 0;
  while (value >= 1024.0 && unit + 1 < std::size(kUnits)) {
    value /= 1024.0;
    ++unit;
  }
  return unit == 0 ? absl::StrCat(bytes, " B") : absl::StrFormat("%.1f %s", value, kUnits[unit]);
}

std::string FormatTimeNs(int64_t ns) {
  const std::time_t seconds = static_cast<std::time_t>(ns / 1'000'000'000);
  std::tm tm{};
  gmtime_r(&seconds, &tm);
  char buffer[32];
  std::strftime(buffer, sizeof(buffer), "%Y-%m-%dT%H:%M:%S", &tm);
  return absl::StrFormat("%s.%03dZ", buffer, static_cast<int>((ns / 1'000'000) % 1000));
}

}  // namespace hybridmap::cli
