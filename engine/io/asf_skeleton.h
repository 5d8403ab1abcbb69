// Internal: the skeleton half of the ASF/AMC reader. parse_asf() turns an
// ASF file into the joints of a Motion plus the map from each bone's AMC
// values to frame-row columns; amc_reader.cpp fills in the frames.
//
// Conventions (those of the CMU Graphics Lab viewer, which the CMU data
// follows):
//  * Joint 0 is "root"; then one joint per bone, depth-first in :hierarchy
//    order (parents first). A bone's joint sits at the base of the bone.
//  * offset = the parent bone's direction * length (ASF directions are in the
//    world-aligned rest frame); children of the root have offset 0; the root
//    offset is `:root position`. A bone with no children gets has_end_site
//    with end_site = its own direction * length.
//  * pre_rotation C = the bone's `axis` angles composed in the stated order,
//    the first letter applied first (axis a b c XYZ: C = Rz(c) Ry(b) Rx(a)).
//    The root's C is identity: in the viewer the root `orientation` cancels
//    out of every joint position, so it is read and ignored.
//  * Rotation dofs compose as Rz * Ry * Rx whatever order `dof` lists them in
//    (the viewer's fixed order; for the "rx ry rz" order of every CMU file
//    this is also the Acclaim reading "first listed, first applied"). So a
//    joint's channels are its translation dofs in file order, then Zrotation,
//    Yrotation, Xrotation for those present; the AMC values are permuted
//    into those columns.
//  * Length dofs (`l`) and translations on bones other than the root cannot
//    be expressed by Motion and are rejected (InvalidArgument).
//  * metres_per_unit = 0.0254 / `:units length` (CMU: lengths are inches
//    divided by that scale; `length 0.45` means 1 unit = 1/0.45 inch).
#pragma once

#include <cstdint>
#include <string_view>
#include <vector>

#include "engine/io/motion.h"
#include "engine/io/reader_limits.h"
#include "mocapdb/status.h"

namespace mocapdb::io {

// Where the i-th AMC value of a bone goes in a frame row.
struct AmcValueTarget {
  std::uint32_t column = 0;
  bool is_angle = false;  // converted to degrees when the AMC is in radians
};

struct AsfSkeleton {
  Motion motion;  // joints, channel_count, metres_per_unit; no frames yet
  // For joint j: targets[first_target[j] .. first_target[j] + dof_count[j]).
  std::vector<std::uint32_t> first_target;
  std::vector<std::uint32_t> dof_count;
  std::vector<AmcValueTarget> targets;
  bool angles_in_degrees = true;  // `:units angle` (default deg)
};

// Errors: InvalidArgument "<source>:<line>: <problem>".
Result<AsfSkeleton> parse_asf(std::string_view text, std::string_view source, const ReaderLimits& limits);

}  // namespace mocapdb::io
