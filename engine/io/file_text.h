// Reading a whole input file into memory for the text readers.
#pragma once

#include <filesystem>
#include <string>

#include "engine/io/reader_limits.h"
#include "mocapdb/status.h"

namespace mocapdb::io {

// Returns the bytes of `path`. IOError (with the OS's reason and the path)
// if it cannot be opened or read; InvalidArgument if it is a directory or
// another non-regular file (FIFO, device), or holds more than `max_bytes`:
// refused before reading when its size says so, else as soon as the bytes
// read pass the bound (a file that grows, or one of /proc whose size is 0).
Result<std::string> read_file_text(const std::filesystem::path& path,
                                   std::uint64_t max_bytes = ReaderLimits{}.max_file_bytes);

}  // namespace mocapdb::io
