// Forward kinematics of an io::Motion, exactly as the contract in
// engine/io/motion.h states it:
//   L_j = C_j * R_j,1 * ... * R_j,k * C_j^T   (rotation channels in file order, degrees)
//   t_j = offset_j with position-channel axes replaced by the channel values
//   G_j = G_parent * L_j,   P_j = P_parent + G_parent * t_j
// Positions are in file units; no resampling or normalisation happens here.
//
// Thread-safety: forward_kinematics may run concurrently on the same Motion
// (it only reads it); its scratch space is per thread.
#pragma once

#include <cstdint>
#include <string_view>

#include "engine/io/motion.h"
#include "mocapdb/status.h"

namespace mocapdb::skeleton {

// Checks what forward_kinematics REQUIRES, so that motions from files or
// storage can be rejected with a message instead of read out of bounds:
// at least one joint and one frame, joint 0 the only root, parents before
// children, channel columns inside channel_count, values.size() ==
// frame_count * channel_count, finite offsets, pre-rotations and frame_time > 0.
// Channel values are not scanned here (compute_features rejects non-finite
// results). Errors: InvalidArgument prefixed with `source_name`.
Status validate_motion(const io::Motion& motion, std::string_view source_name);

// World position of every joint at `frame` into world_positions[joints*3]
// (x,y,z per joint, joint order of motion.joints) and, when world_rotations is
// not null, the world rotation G_j into world_rotations[joints*9] (row-major).
// REQUIRES: validate_motion(motion).ok(), frame < motion.frame_count, the
// output arrays sized as stated. Does not allocate after the first call on a
// thread for a given skeleton size.
void forward_kinematics(const io::Motion& motion, std::uint64_t frame, double* world_positions,
                        double* world_rotations);

// The same with channel values taken from `channels` (channel_count values,
// e.g. an interpolated or edited frame) instead of a stored frame.
void forward_kinematics_row(const io::Motion& motion, const double* channels, double* world_positions,
                            double* world_rotations);

}  // namespace mocapdb::skeleton
