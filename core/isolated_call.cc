#include "core/isolated_call.h"

#include <poll.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <new>

#include "absl/strings/str_cat.h"

namespace hybridmap::core {
namespace {

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
constexpr bool kSanitizerShadow = true;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer)
constexpr bool kSanitizerShadow = true;
#else
constexpr bool kSanitizerShadow = false;
#endif
#else
constexpr bool kSanitizerShadow = false;
#endif

// Exit codes of the child besides 0 (answered).
constexpr int kExitWriteFailed = 1;
constexpr int kExitOutOfMemory = 2;
constexpr int kExitException = 3;

// Caps the child's address space at what it has now plus `budget` bytes.
void LimitAddressSpace(size_t budget) {
  if (budget == 0 || kSanitizerShadow) return;
  unsigned long pages = 0;  // NOLINT(runtime/int): statm's format
  std::FILE* statm = std::fopen("/proc/self/statm", "r");
  if (statm == nullptr) return;
  const bool read = std::fscanf(statm, "%lu", &pages) == 1;
  std::fclose(statm);
  if (!read) return;
  const rlim_t now = static_cast<rlim_t>(pages) * static_cast<rlim_t>(sysconf(_SC_PAGESIZE));
  const rlimit limit{now + budget, now + budget};
  setrlimit(RLIMIT_AS, &limit);
}

// Writes all of `bytes` to `fd`; false on a write error (the parent went away).
bool WriteAll(int fd, const std::string& bytes) {
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return false;
    done += static_cast<size_t>(n);
  }
  return true;
}

// The child dies of its own signals and never runs the parent's handlers (a server's SIGTERM
// handler would start the parent's shutdown from the child; a crash handler would report the
// child's crash as the parent's).
void DefaultSignals() {
  for (int sig = 1; sig < NSIG; ++sig) {
    if (sig != SIGKILL && sig != SIGSTOP) signal(sig, SIG_DFL);
  }
  sigset_t all;
  sigfillset(&all);
  sigprocmask(SIG_UNBLOCK, &all, nullptr);
}

[[noreturn]] void RunChild(int fd, const std::function<std::string()>& work,
                           const IsolatedCallLimits& limits) {
  DefaultSignals();
  LimitAddressSpace(limits.memory_budget_bytes);
  int code = kExitWriteFailed;
  try {
    if (WriteAll(fd, work())) code = 0;
  } catch (const std::bad_alloc&) {
    code = kExitOutOfMemory;
  } catch (...) {
    code = kExitException;
  }
  _exit(code);
}

// Reads the child's answer until it closes the pipe or `timeout_ms` have passed (false then).
bool ReadUntilClosed(int fd, int timeout_ms, std::string* out) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
  char buffer[1 << 16];
  for (;;) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
        deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) return false;
    pollfd p{fd, POLLIN, 0};
    const int ready = poll(&p, 1, static_cast<int>(left.count()));
    if (ready < 0 && errno == EINTR) continue;
    if (ready <= 0) return false;  // timed out (or poll failed): the caller kills the child
    const ssize_t n = read(fd, buffer, sizeof(buffer));
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return true;
    out->append(buffer, static_cast<size_t>(n));
  }
}

absl::Status ChildStatus(int wait_status) {
  if (WIFSIGNALED(wait_status)) {
    const int sig = WTERMSIG(wait_status);
    return absl::InternalError(absl::StrCat("crashed (signal ", sig, ", ", strsignal(sig), ")"));
  }
  if (WIFEXITED(wait_status) && WEXITSTATUS(wait_status) == kExitOutOfMemory) {
    return absl::InternalError("ran out of memory (its budget)");
  }
  if (!WIFEXITED(wait_status) || WEXITSTATUS(wait_status) != 0) {
    return absl::InternalError(
        absl::StrCat("ended without an answer (exit code ", WEXITSTATUS(wait_status), ")"));
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<std::string> RunIsolated(const std::function<std::string()>& work,
                                        const IsolatedCallLimits& limits) {
  const int timeout_ms = limits.timeout_ms;
  int fds[2];
  if (pipe(fds) != 0) return absl::UnavailableError(absl::StrCat("pipe: ", strerror(errno)));
  const pid_t pid = fork();
  if (pid < 0) {
    close(fds[0]);
    close(fds[1]);
    return absl::UnavailableError(absl::StrCat("fork: ", strerror(errno)));
  }
  if (pid == 0) {
    close(fds[0]);
    RunChild(fds[1], work, limits);
  }
  close(fds[1]);
  std::string answer;
  const bool closed = ReadUntilClosed(fds[0], timeout_ms, &answer);
  close(fds[0]);
  if (!closed) kill(pid, SIGKILL);
  int wait_status = 0;
  while (waitpid(pid, &wait_status, 0) < 0 && errno == EINTR) {
  }
  if (!closed) {
    return absl::DeadlineExceededError(absl::StrCat("still running after ", timeout_ms, " ms"));
  }
  if (absl::Status s = ChildStatus(wait_status); !s.ok()) return s;
  return answer;
}

}  // namespace hybridmap::core
