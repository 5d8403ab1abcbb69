// Files written under a private name beside their final one and given that
// name only when whole (compact's copy, salvage's copy and its restored
// snapshot): a crash or a full disk midway never leaves a partial file under
// the final name, and two writers into one folder never share a file.
//
// Thread-safety: free functions, safe from any thread.
#pragma once

#include <filesystem>
#include <string_view>

#include "mocapdb/status.h"

namespace mocapdb::storage {

// "BASE.KIND-PID-N", N a random part (processes of other pid namespaces may
// share the folder; without an entropy source, the clock). Not created: the
// caller creates it exclusively (O_EXCL) and asks again on EEXIST.
std::filesystem::path private_name(const std::filesystem::path& base, std::string_view kind);

// private_name(), created exclusively (mode 0664 less the umask, empty) and
// closed; up to 100 names are tried. IOError naming the last one otherwise.
Result<std::filesystem::path> create_private_file(const std::filesystem::path& base, std::string_view kind);

// Gives `from` the name `to` unless `to` exists: 0, EEXIST or an errno. A
// file system without RENAME_NOREPLACE gets link + unlink (just as atomic).
int rename_no_replace(const std::filesystem::path& from, const std::filesystem::path& to);

// fsync of the folder holding `file` (a new name survives a crash): 0 or an errno.
int fsync_parent_dir(const std::filesystem::path& file);

}  // namespace mocapdb::storage
