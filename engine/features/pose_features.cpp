// features_from_positions: heading frames, then the three feature groups.
#include <cmath>
#include <numbers>
#include <vector>

#include "engine/features/features.h"
#include "engine/skeleton/canonical.h"

namespace mocapdb::features {
namespace {

using skeleton::CanonicalJoint;
using J = CanonicalJoint;
constexpr int kJoints = skeleton::kCanonicalJointCount;
constexpr int kPoseStride = kJoints * 3;
constexpr double kTiny = 1e-9;

struct Vec3 {
  double x = 0, y = 0, z = 0;
};
Vec3 operator-(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
Vec3 operator*(Vec3 a, double s) { return {a.x * s, a.y * s, a.z * s}; }
Vec3 cross(Vec3 a, Vec3 b) { return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x}; }
double norm(Vec3 a) { return std::sqrt(a.x * a.x + a.y * a.y + a.z * a.z); }
// Unit vector, or zero when `a` is (numerically) zero relative to `scale`.
Vec3 unit_or_zero(Vec3 a, double scale) {
  const double n = norm(a);
  return n > kTiny * scale ? a * (1.0 / n) : Vec3{};
}

Vec3 joint(const double* pose, J j) {
  const double* p = pose + skeleton::index_of(j) * 3;
  return {p[0], p[1], p[2]};
}

// Rotation about +Y by -heading: world -> heading frame.
struct Heading {
  double cos_h = 1, sin_h = 0;
  Vec3 apply(Vec3 v) const { return {v.x * cos_h - v.z * sin_h, v.y, v.x * sin_h + v.z * cos_h}; }
};

// Left-minus-right across the hips and shoulders (each normalised), 3D.
Vec3 across_vector(const double* pose, double height) {
  return unit_or_zero(joint(pose, J::kLeftHip) - joint(pose, J::kRightHip), height) +
         unit_or_zero(joint(pose, J::kLeftShoulder) - joint(pose, J::kRightShoulder), height);
}

// Heading angle per frame (radians, atan2(forward.x, forward.z)); degenerate
// frames inherit from their neighbours as features.h states.
std::vector<double> heading_angles(const double* positions, uint32_t frames, double height) {
  std::vector<double> angle(frames, 0.0);
  std::vector<bool> valid(frames, false);
  int64_t first_valid = -1;
  for (uint32_t t = 0; t < frames; ++t) {
    Vec3 a = across_vector(positions + size_t{t} * kPoseStride, height);
    const Vec3 forward{-a.z, 0, a.x};  // across x up, up = +Y
    if (std::hypot(forward.x, forward.z) > 1e-6) {
      angle[t] = std::atan2(forward.x, forward.z);
      valid[t] = true;
      if (first_valid < 0) first_valid = t;
    }
  }
  if (first_valid < 0) return angle;
  for (uint32_t t = 0; t < frames; ++t) {
    if (!valid[t]) angle[t] = t < first_valid ? angle[first_valid] : angle[t - 1];
  }
  return angle;
}

double wrap_angle(double a) {
  while (a > std::numbers::pi) a -= 2 * std::numbers::pi;
  while (a < -std::numbers::pi) a += 2 * std::numbers::pi;
  return a;
}

void put(float* row, int offset, int joint_slot, Vec3 v) {
  row[offset + joint_slot * 3] = static_cast<float>(v.x);
  row[offset + joint_slot * 3 + 1] = static_cast<float>(v.y);
  row[offset + joint_slot * 3 + 2] = static_cast<float>(v.z);
}

// Positions and angles of one frame; relative[] receives the root-relative
// heading-frame positions / H used later for velocities.
void pose_groups(const double* pose, const Heading& heading, double height, float* row, Vec3* relative) {
  const double inv_h = 1.0 / height;
  const Vec3 root = joint(pose, J::kRoot);
  for (int j = 1; j < kJoints; ++j) {
    relative[j] = heading.apply(joint(pose, skeleton::joint_at(j)) - root) * inv_h;
    put(row, kPositionOffset, j, relative[j]);
    const J parent = skeleton::canonical_parent(skeleton::joint_at(j));
    const Vec3 bone = joint(pose, skeleton::joint_at(j)) - joint(pose, parent);
    put(row, kAngleOffset, j, heading.apply(unit_or_zero(bone, height)));
  }
  relative[0] = Vec3{};
  const Vec3 spine = joint(pose, J::kNeck) - root;
  const double lower_ankle = std::min(joint(pose, J::kLeftAnkle).y, joint(pose, J::kRightAnkle).y);
  put(row, kPositionOffset, 0, {root.y * inv_h, lower_ankle * inv_h, unit_or_zero(spine, height).y});
  const Vec3 normal = unit_or_zero(cross(across_vector(pose, height), spine), height * height);
  put(row, kAngleOffset, 0, heading.apply(normal));
}

// Central difference index pair and time span for frame t.
void difference_span(uint32_t t, uint32_t frames, double dt, uint32_t* lo, uint32_t* hi, double* span) {
  *lo = t > 0 ? t - 1 : 0;
  *hi = t + 1 < frames ? t + 1 : frames - 1;
  *span = (*hi - *lo) * dt;
}

}  // namespace

void features_from_positions(const double* positions, uint32_t frames, double fps, double height_units,
                             float* out) {
  const std::vector<double> angle = heading_angles(positions, frames, height_units);
  std::vector<Vec3> relative(size_t{frames} * kJoints);
  std::vector<Heading> headings(frames);
  for (uint32_t t = 0; t < frames; ++t) {
    headings[t] = {std::cos(angle[t]), std::sin(angle[t])};
    pose_groups(positions + size_t{t} * kPoseStride, headings[t], height_units, out + size_t{t} * kFeatureDim,
                relative.data() + size_t{t} * kJoints);
  }
  const double dt = 1.0 / fps, inv_h = 1.0 / height_units;
  for (uint32_t t = 0; t < frames; ++t) {
    float* row = out + size_t{t} * kFeatureDim;
    uint32_t lo, hi;
    double span;
    difference_span(t, frames, dt, &lo, &hi, &span);
    if (span <= 0) {
      for (int k = 0; k < kGroupDim; ++k) row[kVelocityOffset + k] = 0;
      continue;
    }
    const double inv_span = 1.0 / span;
    for (int j = 1; j < kJoints; ++j) {
      put(row, kVelocityOffset, j, (relative[size_t{hi} * kJoints + j] - relative[size_t{lo} * kJoints + j]) * inv_span);
    }
    const Vec3 travel = joint(positions + size_t{hi} * kPoseStride, J::kRoot) -
                        joint(positions + size_t{lo} * kPoseStride, J::kRoot);
    const Vec3 local = headings[t].apply(travel) * (inv_h * inv_span);
    put(row, kVelocityOffset, 0, {local.x, wrap_angle(angle[hi] - angle[lo]) * inv_span, local.z});
  }
}

}  // namespace mocapdb::features
