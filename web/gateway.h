// The web gateway (`hybridmap web`): an HTTP server on loopback that answers a JSON API over the
// Query and Admin RPCs of one hybridmapd, streams its WatchMap events as server-sent events, and
// serves the viewer page (web/page/) with three.js and draco3d from the project's node_modules.
// A client of hybridmapd like any other (client/): it holds no map state of its own, and every
// answer names the version it was computed at. The API is in docs/web.md.
//
// Threads: httplib's pool answers requests (one thread per open event stream); the client
// library is thread-safe. Serve() blocks until Stop() is called from another thread.
#ifndef HYBRIDMAP_WEB_GATEWAY_H_
#define HYBRIDMAP_WEB_GATEWAY_H_

#include <chrono>
#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace hybridmap::web {

struct GatewayOptions {
  std::string server;  // hybridmapd, host:port
  std::string listen_host = "127.0.0.1";
  int listen_port = 8080;        // 0: any free port
  std::string page_dir;          // index.html, viewer.js (core/data_dirs.h finds it)
  std::string node_modules_dir;  // three/, draco3d/ (npm ci --prefix tools)
  // An event stream re-arms its WatchMap this often (and sends a keep-alive comment), so that a
  // closed browser tab frees its thread within this long.
  std::chrono::milliseconds watch_slice{5000};
};

class Gateway {
 public:
  explicit Gateway(GatewayOptions options);
  ~Gateway();
  Gateway(const Gateway&) = delete;
  Gateway& operator=(const Gateway&) = delete;

  // Binds the listening socket; returns the bound port. UNAVAILABLE when it cannot.
  absl::StatusOr<int> Bind();
  // Answers requests until Stop(). Call after Bind().
  absl::Status Serve();
  void Stop();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace hybridmap::web

#endif  // HYBRIDMAP_WEB_GATEWAY_H_
