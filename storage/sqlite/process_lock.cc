#include "storage/sqlite/process_lock.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <string>
#include <utility>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"

namespace hybridmap::storage {
namespace {

// What the lock file says of its holder ("" when it cannot be read).
std::string HolderOf(int fd) {
  char buffer[32] = {};
  const ssize_t n = pread(fd, buffer, sizeof(buffer) - 1, 0);
  if (n <= 0) return "";
  return std::string(absl::StripAsciiWhitespace(std::string(buffer, static_cast<size_t>(n))));
}

}  // namespace

absl::StatusOr<std::unique_ptr<ProcessLock>> ProcessLock::Acquire(const std::string& db_path) {
  if (db_path == ":memory:") {
    return std::unique_ptr<ProcessLock>(new ProcessLock("", -1));
  }
  std::string path = db_path + ".lock";
  const int fd = open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0) {
    return absl::UnavailableError(
        absl::StrCat("cannot create the lock file ", path, ": ", std::strerror(errno)));
  }
  if (flock(fd, LOCK_EX | LOCK_NB) != 0) {
    const int error = errno;
    const std::string holder = HolderOf(fd);
    close(fd);
    if (error == EWOULDBLOCK) {
      return absl::FailedPreconditionError(
          absl::StrCat("database ", db_path, " is in use by another hybridmapd",
                       holder.empty() ? "" : absl::StrCat(" (pid ", holder, ")"), "; stop it, or ",
                       "give this one another --db (lock file ", path, ")"));
    }
    return absl::UnavailableError(absl::StrCat("cannot lock ", path, ": ", std::strerror(error)));
  }
  const std::string pid = absl::StrCat(getpid(), "\n");
  if (ftruncate(fd, 0) != 0 || pwrite(fd, pid.data(), pid.size(), 0) < 0) {
    // The lock holds without the pid; only the message of a second process is poorer.
  }
  return std::unique_ptr<ProcessLock>(new ProcessLock(std::move(path), fd));
}

ProcessLock::~ProcessLock() {
  if (fd_ >= 0) close(fd_);  // releases the flock; the file stays (removing it would race)
}

}  // namespace hybridmap::storage
