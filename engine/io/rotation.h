// Small 3x3 rotation helpers (row-major, column vectors: v' = R v) used by
// the ASF reader (bone axis matrices) and the BVH writer (baking them).
#pragma once

#include <array>

#include "engine/io/motion.h"

namespace mocapdb::io {

using Mat3 = std::array<double, 9>;

inline constexpr Mat3 kIdentity3 = {1, 0, 0, 0, 1, 0, 0, 0, 1};

// The elementary rotation of `degrees` about the axis of rotation channel
// `axis` (kXrotation, kYrotation or kZrotation).
Mat3 elementary_rotation(Channel axis, double degrees);
Mat3 multiply(const Mat3& a, const Mat3& b);
Mat3 transpose(const Mat3& a);
bool is_identity(const Mat3& a);

// Angles (degrees) z, y, x with Rz(z) * Ry(y) * Rx(x) == r, for a rotation
// matrix r; y in [-90, 90]. At the gimbal lock (|y| = 90) x is set to 0.
std::array<double, 3> euler_zyx_degrees(const Mat3& r);

}  // namespace mocapdb::io
