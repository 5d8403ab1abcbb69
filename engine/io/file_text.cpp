#include "engine/io/file_text.h"

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <memory>

namespace mocapdb::io {
namespace {

struct FileCloser {
  void operator()(std::FILE* f) const { std::fclose(f); }
};

Status os_error(const std::filesystem::path& path, std::string_view what, int err) {
  std::string msg = path.string();
  msg += ": ";
  msg += what;
  msg += ": ";
  msg += std::strerror(err);
  return Status::IOError(std::move(msg));
}

}  // namespace

Result<std::string> read_file_text(const std::filesystem::path& path, std::uint64_t max_bytes) {
  std::error_code ec;
  auto type = std::filesystem::status(path, ec).type();
  if (type == std::filesystem::file_type::directory) {
    return Status::InvalidArgument(path.string() + ": is a directory, not a file");
  }
  // A FIFO or device (/dev/zero) could be read forever.
  if (!ec && type != std::filesystem::file_type::regular) {
    return Status::InvalidArgument(path.string() + ": not a regular file");
  }
  std::unique_ptr<std::FILE, FileCloser> file(std::fopen(path.c_str(), "rb"));
  if (!file) return os_error(path, "cannot open", errno);
  std::string text;
  // Size from the file itself (not from its contents), grown as read so a
  // file that changes size while being read is still read correctly.
  const auto too_large = [&] {
    return Status::InvalidArgument(path.string() + ": larger than " + std::to_string(max_bytes) +
                                   " bytes: not read");
  };
  auto size = std::filesystem::file_size(path, ec);
  if (!ec && size > max_bytes) return too_large();
  if (!ec) text.reserve(static_cast<std::size_t>(size));
  char buffer[1 << 16];
  for (;;) {
    std::size_t n = std::fread(buffer, 1, sizeof buffer, file.get());
    if (text.size() + n > max_bytes) return too_large();  // grew while read
    text.append(buffer, n);
    if (n < sizeof buffer) break;
  }
  if (std::ferror(file.get())) return os_error(path, "read failed", errno);
  return text;
}

}  // namespace mocapdb::io
