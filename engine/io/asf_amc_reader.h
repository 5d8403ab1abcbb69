// ASF/AMC (Acclaim skeleton + motion) reader: an ASF skeleton and one AMC
// motion -> Motion. The conventions (joint order, offsets, pre_rotation,
// channel order, units) are stated in asf_skeleton.h; in short: one joint per
// bone plus "root", pre_rotation = the bone's axis matrix C, rotation
// channels Zrotation/Yrotation/Xrotation (those the bone has) so that
// C * Rz * Ry * Rx * C^T is the CMU viewer's local rotation, angles always in
// degrees (converted when the file says :RADIANS), metres_per_unit = 0.0254 /
// `:units length`.
//
// AMC rules: header lines (`#` comments, :FULLY-SPECIFIED, :DEGREES,
// :RADIANS -- without either, the ASF's `:units angle` -- and an optional
// :SAMPLES-PER-SECOND n) then frames: a line holding the
// frame number (each one more than the previous), followed by one line per
// bone with dofs, "<bone> v1 .. vk", bones in any order. Every bone with
// dofs must appear exactly once per frame with exactly its dof count of
// values. AMC files do not state a frame rate: 120 fps (the CMU capture
// rate) unless :SAMPLES-PER-SECOND says otherwise.
//
// Errors: InvalidArgument "<file>:<line>: <problem>" naming the ASF or the AMC
// (unknown bone, missing bone, wrong value count, non-numbers, NaN/inf, ...).
// Thread-safety: reentrant.
#pragma once

#include <filesystem>
#include <string_view>

#include "engine/io/motion.h"
#include "engine/io/reader_limits.h"
#include "mocapdb/status.h"

namespace mocapdb::io {

Result<Motion> parse_asf_amc(std::string_view asf_text, std::string_view amc_text, std::string_view asf_name,
                             std::string_view amc_name, const ReaderLimits& limits = {});

// IOError if a file cannot be read.
Result<Motion> read_asf_amc_files(const std::filesystem::path& asf, const std::filesystem::path& amc,
                                  const ReaderLimits& limits = {});

// The .asf file in the AMC's folder whose stem is the longest prefix of the
// AMC's stem (01.asf + 01_01.amc; charleston.asf + charleston1.amc); ties
// (only possible through .asf/.ASF) go to the lexicographically first path.
// NotFound naming the AMC if there is none; IOError if the folder cannot be
// listed.
Result<std::filesystem::path> find_asf_for_amc(const std::filesystem::path& amc);

}  // namespace mocapdb::io
