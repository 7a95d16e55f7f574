// The C++ client of a hybridmapd server: admin calls and session state, as plain structs.
//
// Every call carries a deadline (ClientOptions::deadline, default kDefaultDeadline) and returns
// the server's status translated to absl::Status (same code, the server's message). Calls do not
// retry; ScanUploader does that for uploads.
//
// Thread safety: a Client may be used from several threads at once (gRPC stubs are thread-safe).
#ifndef HYBRIDMAP_CLIENT_CLIENT_H_
#define HYBRIDMAP_CLIENT_CLIENT_H_

#include <chrono>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"

namespace grpc {
class Channel;
}  // namespace grpc

namespace hybridmap::client {

// Deadline of every unary call.
inline constexpr std::chrono::milliseconds kDefaultDeadline{10'000};
// Where the CLI connects when neither --server nor $HYBRIDMAP_SERVER says otherwise.
inline constexpr char kDefaultServerAddress[] = "127.0.0.1:50051";
inline constexpr char kServerAddressEnvVar[] = "HYBRIDMAP_SERVER";

// $HYBRIDMAP_SERVER when set and non-empty, else kDefaultServerAddress.
std::string DefaultServerAddress();

// An insecure channel to `address` ("host:port"). Connects lazily.
std::shared_ptr<grpc::Channel> CreateChannel(const std::string& address);

struct MapSummary {
  std::string map_id;
  std::string description;
  int64_t created_ns = 0;  // server clock, ns since the Unix epoch
};

struct SessionInfo {
  std::string session_id;
  std::string robot_id;
  uint64_t scan_count = 0;
  uint64_t last_seq = 0;
  int64_t first_stamp_ns = 0;
  int64_t last_stamp_ns = 0;
};

struct MapInfo {
  MapSummary summary;
  uint64_t scans = 0;
  uint64_t robots = 0;
  uint64_t sessions = 0;
  uint64_t bytes = 0;  // stored compressed payload bytes
  uint64_t points = 0;
  std::vector<std::string> robot_ids;
  std::vector<SessionInfo> session_infos;
};

struct SessionState {
  bool exists = false;    // false: nothing stored yet (last_seq 0)
  std::string robot_id;   // robot the session is bound to; empty when it does not exist
  uint64_t last_seq = 0;  // highest durable seq
  uint64_t scan_count = 0;
};

struct ClientOptions {
  std::chrono::milliseconds deadline = kDefaultDeadline;  // per unary call
};

class Client {
 public:
  explicit Client(std::shared_ptr<grpc::Channel> channel, ClientOptions options = {});
  ~Client();
  Client(const Client&) = delete;
  Client& operator=(const Client&) = delete;

  // ALREADY_EXISTS when the name is taken, INVALID_ARGUMENT for a bad name.
  absl::StatusOr<MapSummary> CreateMap(const std::string& map_id, const std::string& description);
  // Every map, ordered by name.
  absl::StatusOr<std::vector<MapSummary>> ListMaps();
  // NOT_FOUND for an unknown map.
  absl::StatusOr<MapInfo> GetMapInfo(const std::string& map_id);
  // Last durable seq of a session (exists == false when nothing is stored yet).
  absl::StatusOr<SessionState> GetSessionState(const std::string& map_id,
                                               const std::string& session_id);

  const std::shared_ptr<grpc::Channel>& channel() const { return channel_; }
  const ClientOptions& options() const { return options_; }

 private:
  struct Stubs;
  std::shared_ptr<grpc::Channel> channel_;
  const ClientOptions options_;
  std::unique_ptr<Stubs> stubs_;
};

}  // namespace hybridmap::client

#endif  // HYBRIDMAP_CLIENT_CLIENT_H_
