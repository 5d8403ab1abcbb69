// Reading a whole input file into memory for the text readers.
#pragma once

#include <filesystem>
#include <string>

#include "engine/io/reader_limits.h"
#include "mocapdb/status.h"

namespace mocapdb::io {

// Returns the bytes of `path`. IOError (with the OS's reason and the path)
// if it cannot be opened or read; InvalidArgument if it is a directory or
// another non-regular file (FIFO, device) or larger than `max_bytes` (refused
// before it is read).
Result<std::string> read_file_text(const std::filesystem::path& path,
                                   std::uint64_t max_bytes = ReaderLimits{}.max_file_bytes);

}  // namespace mocapdb::io
