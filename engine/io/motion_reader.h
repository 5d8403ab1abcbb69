// read_motion_file: one entry point for every supported motion file,
// dispatching on the extension (case-insensitive):
//   .bvh  -> read_bvh_file
//   .amc  -> read_asf_amc_files with `asf_override` if given, else the ASF
//            that find_asf_for_amc picks (NotFound naming the AMC if none)
//   .asf  -> InvalidArgument: a skeleton alone is not a clip
//   other -> NotSupported naming the file
// Thread-safety: reentrant.
#pragma once

#include <filesystem>
#include <optional>

#include "engine/io/motion.h"
#include "engine/io/reader_limits.h"
#include "mocapdb/status.h"

namespace mocapdb::io {

Result<Motion> read_motion_file(const std::filesystem::path& path,
                                const std::optional<std::filesystem::path>& asf_override = std::nullopt,
                                const ReaderLimits& limits = {});

// True if read_motion_file would try to read `path` as a clip (.bvh, .amc),
// for folder imports that walk a tree and skip everything else.
bool is_motion_file(const std::filesystem::path& path);

}  // namespace mocapdb::io
