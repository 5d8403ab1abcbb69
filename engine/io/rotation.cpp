#include "engine/io/rotation.h"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace mocapdb::io {
namespace {
constexpr double kDegToRad = std::numbers::pi / 180.0;
constexpr double kRadToDeg = 180.0 / std::numbers::pi;
}  // namespace

Mat3 elementary_rotation(Channel axis, double degrees) {
  const double c = std::cos(degrees * kDegToRad);
  const double s = std::sin(degrees * kDegToRad);
  switch (axis) {
    case Channel::kXrotation: return {1, 0, 0, 0, c, -s, 0, s, c};
    case Channel::kYrotation: return {c, 0, s, 0, 1, 0, -s, 0, c};
    case Channel::kZrotation: return {c, -s, 0, s, c, 0, 0, 0, 1};
    default: return kIdentity3;
  }
}

Mat3 multiply(const Mat3& a, const Mat3& b) {
  Mat3 r{};
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      r[i * 3 + j] = a[i * 3] * b[j] + a[i * 3 + 1] * b[3 + j] + a[i * 3 + 2] * b[6 + j];
    }
  }
  return r;
}

Mat3 transpose(const Mat3& a) { return {a[0], a[3], a[6], a[1], a[4], a[7], a[2], a[5], a[8]}; }

bool is_identity(const Mat3& a) { return a == kIdentity3; }

std::array<double, 3> euler_zyx_degrees(const Mat3& r) {
  // r = Rz(z) Ry(y) Rx(x): r20 = -sin y, r21 = cos y sin x, r22 = cos y cos x,
  // r10 = sin z cos y, r00 = cos z cos y.
  const double sy = std::clamp(-r[6], -1.0, 1.0);
  const double y = std::asin(sy);
  const double cy = std::sqrt(r[7] * r[7] + r[8] * r[8]);
  double x = 0;
  double z = 0;
  if (cy > 1e-12) {
    x = std::atan2(r[7], r[8]);
    z = std::atan2(r[3], r[0]);
  } else {
    // Gimbal lock: only z - x (or z + x) is determined; put it all in z.
    z = std::atan2(-r[1], r[4]);
  }
  return {z * kRadToDeg, y * kRadToDeg, x * kRadToDeg};
}

}  // namespace mocapdb::io
