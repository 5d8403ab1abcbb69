// write_bvh: a Motion as BVH text.
//
// Joints whose pre_rotation is the identity (all of a BVH-sourced Motion)
// are written exactly: names, hierarchy, offsets, End Sites, channels and
// every value in shortest round-trip form (std::to_chars), so
// parse_bvh(write_bvh(m)) reproduces m bit for bit whenever m's joints are in
// depth-first order (as both readers produce; otherwise the joints come back
// reordered depth-first, children in index order, with the same content).
//
// Joints with a non-identity pre_rotation C (ASF/AMC bones) are baked: BVH
// has no pre-rotation, so such a joint is written with its position channels
// followed by Zrotation Yrotation Xrotation, whose angles re-express
// C * R(channels) * C^T as Z-Y-X Euler angles. Forward kinematics of the
// result equals the original to rounding (~1e-12 degrees); the numbers are not
// the AMC's. A baked joint without rotation channels keeps none.
//
// Errors: InvalidArgument for an inconsistent Motion (parents not before
// children, channel columns not tiling the row, values size, non-finite
// values, frame_time <= 0) and for a joint name parse_bvh would not read
// back as it is (it must be words separated by single spaces, without other
// whitespace, none a brace, none after the first one of OFFSET CHANNELS
// JOINT ROOT MOTION);
// NotSupported for more than one root.
// Thread-safety: reentrant.
#pragma once

#include <string>

#include "engine/io/motion.h"
#include "mocapdb/status.h"

namespace mocapdb::io {

Result<std::string> write_bvh(const Motion& motion);

}  // namespace mocapdb::io
