// Speed normalisation: a clip's pose velocities divided by their median
// norm over the clip, so that one motion performed at another tempo or
// energy (a style: active, tired, old) keeps its velocity profile while
// positions and angles, which carry the pose, are untouched.
//
// Pose velocity norm of a frame = the Euclidean norm of its raw velocity
// group without the root's three slots (lateral speed, yaw rate, forward
// speed stay in heights and radians per second: they separate walk from
// run and dash). The scale is the median of the norms over the frames
// given (the upper median for an even count), at least 0.02 (heights per
// second: a clip without motion, or a held pose's capture noise, is not
// scaled up to look like motion). Measured (docs/DEFAULTS.md, Round 12):
// a database of `active` dataset-2 takes queried with `normal` ones, P@1
// 0.731 -> 0.849, without loss the other way round or leave-one-out.
//
// Thread-safety: pure functions.
#pragma once

#include <cstddef>
#include <cstdint>

namespace mocapdb::features {

// raw: frames x kFeatureDim RAW features (compute_features output), e.g. a
// clip's active range. REQUIRES: raw holds `frames` rows (0 frames: 1).
double speed_scale(const float* raw, std::uint32_t frames);

// Divides the pose velocity slots of `rows` consecutive raw rows by scale
// (each value as float(value / scale)). REQUIRES: scale > 0.
void apply_speed_scale(float* raw, std::size_t rows, double scale);

}  // namespace mocapdb::features
