// BVH (Biovision Hierarchy) reader: text -> Motion (see motion.h for the
// forward-kinematics contract the result obeys).
//
// Accepted: one ROOT; JOINT / End Site nesting to ReaderLimits::max_depth;
// OFFSET x y z; CHANNELS n (0 <= n <= 6) naming Xposition Yposition Zposition
// Xrotation Yrotation Zrotation in any order (names case-insensitive, each at
// most once per joint); at most one End Site per joint; LF or CRLF line
// ends, tabs, exponents, a leading '+', a UTF-8 byte-order mark. The
// hierarchy is free-form (tokens separated by any whitespace).
//
// Frame rows (explicit rule): after "Frames: N" and "Frame Time: t" come
// exactly N non-empty lines of exactly channel_count numbers each. Blank
// lines are skipped. Fewer rows than N is an error naming the line where the
// file ends; any non-blank text after row N is an error naming its line.
// N must be >= 1; t must be finite and > 0.
//
// Errors: every malformed input returns InvalidArgument
// "<source_name>:<line>: <problem>" (also for exceeded ReaderLimits). Memory
// is never reserved beyond what the remaining text could hold, so a header
// claiming 10^12 frames cannot cause a large allocation.
//
// Thread-safety: the functions are reentrant; distinct calls may run in
// parallel.
#pragma once

#include <filesystem>
#include <string_view>

#include "engine/io/motion.h"
#include "engine/io/reader_limits.h"
#include "mocapdb/status.h"

namespace mocapdb::io {

// Parses BVH `text`; `source_name` (usually the path) prefixes every error.
Result<Motion> parse_bvh(std::string_view text, std::string_view source_name, const ReaderLimits& limits = {});

// Reads and parses the file at `path`. IOError if it cannot be read.
Result<Motion> read_bvh_file(const std::filesystem::path& path, const ReaderLimits& limits = {});

}  // namespace mocapdb::io
