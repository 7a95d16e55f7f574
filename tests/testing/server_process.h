// Starts the real hybridmapd as a child process on 127.0.0.1 for end-to-end tests.
#ifndef HYBRIDMAP_TESTS_TESTING_SERVER_PROCESS_H_
#define HYBRIDMAP_TESTS_TESTING_SERVER_PROCESS_H_

#include <sys/types.h>

#include <string>
#include <vector>

namespace hybridmap::testing {

// A scratch directory removed (recursively) on destruction.
class TempDir {
 public:
  TempDir();
  ~TempDir();
  const std::string& path() const { return path_; }
  std::string File(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

class ServerProcess {
 public:
  // `db`: an SQLite file (--db), or a postgres:// URI (--store). With HYBRIDMAP_E2E_STORE=postgres
  // in the environment an SQLite path stands for a PostgreSQL database of its own (one per path,
  // on a server the test process starts), so an e2e test that only talks to hybridmapd runs on
  // PostgreSQL unchanged.
  ServerProcess(std::string binary, std::string db, std::string workdir);
  ~ServerProcess();  // SIGKILLs a server still running

  // Starts hybridmapd on 127.0.0.1:port (0: any free port) and waits until it listens.
  // Returns false (with a gtest failure) when it does not come up within 20 s.
  bool Start(int port = 0, const std::vector<std::string>& extra_args = {});
  void Kill();      // SIGKILL, waits for the process
  int Terminate();  // SIGTERM, returns the exit status (-1 on signal death)
  bool running() const { return pid_ > 0; }
  pid_t pid() const { return pid_; }  // -1 when not running
  int port() const { return port_; }
  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }

 private:
  std::string binary_;
  std::string db_;
  std::string workdir_;
  pid_t pid_ = -1;
  int port_ = 0;
};

// Runs a command to completion; returns its exit status and its stdout in `output`.
int RunCommand(const std::vector<std::string>& argv, std::string* output);

}  // namespace hybridmap::testing

#endif  // HYBRIDMAP_TESTS_TESTING_SERVER_PROCESS_H_
