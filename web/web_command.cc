#include "web/web_command.h"

#include <pthread.h>

#include <csignal>
#include <fstream>
#include <iostream>
#include <memory>
#include <string>
#include <thread>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "client/client.h"
#include "core/data_dirs.h"
#include "web/gateway.h"

namespace hybridmap::web {
namespace {

struct WebArgs {
  std::string server;
  std::string listen = "127.0.0.1:8080";
  std::string port_file;
  GatewayOptions gateway;
};

// Ends the command with `code` after saying why (the CLI's convention: CLI::RuntimeError with the
// message, printed by the app's runner).
[[noreturn]] void Fail(const std::string& message, int code) {
  throw CLI::RuntimeError(absl::StrCat("web: ", message), code);
}

void ParseListen(WebArgs* args) {
  const size_t colon = args->listen.rfind(':');
  int port = -1;
  if (colon == std::string::npos || !absl::SimpleAtoi(args->listen.substr(colon + 1), &port) ||
      port < 0 || port > 65535) {
    Fail(absl::StrCat("--listen '", args->listen, "' must be HOST:PORT (port 0..65535)"), 2);
  }
  args->gateway.listen_host = args->listen.substr(0, colon);
  args->gateway.listen_port = port;
}

void Run(WebArgs& args) {
  ParseListen(&args);
  args.gateway.server = args.server;
  if (args.gateway.page_dir.empty()) args.gateway.page_dir = core::FindWebPageDir();
  if (args.gateway.node_modules_dir.empty()) {
    args.gateway.node_modules_dir = core::FindNodeModulesDir();
  }
  if (args.gateway.page_dir.empty() || args.gateway.node_modules_dir.empty()) {
    Fail(
        "the viewer's page or its npm packages (three, draco3d) are not found; give --page and "
        "--node-modules, or run scripts/setup (npm ci --prefix tools)",
        1);
  }
  // SIGINT/SIGTERM are taken by one thread (sigwait), blocked everywhere else: set before the
  // HTTP server starts its threads.
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);
  Gateway gateway(args.gateway);
  absl::StatusOr<int> port = gateway.Bind();
  if (!port.ok()) Fail(std::string(port.status().message()), 1);
  if (!args.port_file.empty()) std::ofstream(args.port_file) << *port << "\n";
  std::cerr << "web: viewer of " << args.server << " on http://" << args.gateway.listen_host << ":"
            << *port << "/\n";
  std::thread stopper([&gateway, set] {
    int signal = 0;
    sigwait(&set, &signal);
    gateway.Stop();
  });
  const absl::Status served = gateway.Serve();
  pthread_kill(stopper.native_handle(), SIGTERM);  // a stop not caused by a signal
  stopper.join();
  if (!served.ok()) Fail(std::string(served.message()), 1);
}

}  // namespace

void AddWebCommand(CLI::App& app) {
  auto args = std::make_shared<WebArgs>();
  CLI::App* web = app.add_subcommand(
      "web", "serve the web viewer and an HTTP JSON API over a hybridmapd (docs/web.md)");
  args->server = client::DefaultServerAddress();
  web->add_option("--server", args->server, "hybridmapd address host:port")->capture_default_str();
  web->add_option("--listen", args->listen, "HTTP address host:port (port 0: any free port)")
      ->capture_default_str();
  web->add_option("--port-file", args->port_file, "write the bound port here once listening");
  web->add_option("--page", args->gateway.page_dir, "the viewer page (default: web/page, found)");
  web->add_option("--node-modules", args->gateway.node_modules_dir,
                  "npm packages three and draco3d (default: tools/node_modules, found)");
  web->callback([args] { Run(*args); });
}

}  // namespace hybridmap::web
