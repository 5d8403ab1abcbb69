#include "storage/private_file.h"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>  // renameat2, RENAME_NOREPLACE
#include <chrono>
#include <cstdint>
#include <cstring>
#include <random>
#include <string>

namespace mocapdb::storage {

std::filesystem::path private_name(const std::filesystem::path& base, std::string_view kind) {
  // Each call draws anew: the clock, a per-process counter and, where
  // there is one, the system's entropy source.
  static std::atomic<std::uint64_t> calls{0};
  std::uint64_t noise = static_cast<std::uint64_t>(std::chrono::steady_clock::now().time_since_epoch().count());
  noise ^= (calls.fetch_add(1) + 1) * 0x9E3779B97F4A7C15ull;
  try {
    noise ^= std::random_device{}();
  } catch (...) {  // no entropy source: the clock and the counter (the exclusive create still decides)
  }
  noise ^= noise >> 29;
  return base.string() + "." + std::string(kind) + "-" + std::to_string(::getpid()) + "-" +
         std::to_string(noise % 1000000);
}

Result<std::filesystem::path> create_private_file(const std::filesystem::path& base, std::string_view kind) {
  for (int attempt = 0;; ++attempt) {
    std::filesystem::path name = private_name(base, kind);
    const int fd = ::open(name.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0664);
    if (fd >= 0) {
      ::close(fd);
      return name;
    }
    if (errno != EEXIST || attempt == 100)
      return Status::IOError("create " + name.string() + ": " + std::strerror(errno));
  }
}

int rename_no_replace(const std::filesystem::path& from, const std::filesystem::path& to) {
  if (::renameat2(AT_FDCWD, from.c_str(), AT_FDCWD, to.c_str(), RENAME_NOREPLACE) == 0) return 0;
  if (errno != EINVAL && errno != ENOSYS && errno != ENOTSUP) return errno;
  if (::link(from.c_str(), to.c_str()) != 0) return errno;
  ::unlink(from.c_str());
  return 0;
}

int fsync_parent_dir(const std::filesystem::path& file) {
  const std::filesystem::path parent = file.has_parent_path() ? file.parent_path() : std::filesystem::path(".");
  const int dir = ::open(parent.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir < 0) return errno;
  const int rc = ::fsync(dir) != 0 ? errno : 0;
  ::close(dir);
  return rc;
}

}  // namespace mocapdb::storage
