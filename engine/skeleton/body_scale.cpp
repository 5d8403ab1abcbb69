#include "engine/skeleton/body_scale.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "engine/skeleton/forward_kinematics.h"

namespace mocapdb::skeleton {
namespace {

using J = CanonicalJoint;
constexpr size_t kMaxSampleFrames = 16;

struct KnownUnit {
  double metres;
};
constexpr KnownUnit kKnownUnits[] = {{1.0}, {0.01}, {0.001}, {0.0254}, {0.3048}, {0.0254 / 0.45}};
constexpr double kMinPlausibleHeight = 1.2, kMaxPlausibleHeight = 2.3;

const double* at(const double* pose, J j) { return pose + index_of(j) * 3; }

double distance(const double* a, const double* b) {
  const double dx = a[0] - b[0], dy = a[1] - b[1], dz = a[2] - b[2];
  return std::sqrt(dx * dx + dy * dy + dz * dz);
}

// Bone chain of one pose in file units (see header).
double chain_length(const double* pose) {
  auto d = [pose](J a, J b) { return distance(at(pose, a), at(pose, b)); };
  const double legs = 0.5 * (d(J::kLeftHip, J::kLeftKnee) + d(J::kLeftKnee, J::kLeftAnkle) +
                             d(J::kRightHip, J::kRightKnee) + d(J::kRightKnee, J::kRightAnkle));
  const double trunk = d(J::kRoot, J::kChest) + d(J::kChest, J::kNeck) + d(J::kNeck, J::kHead);
  // Drop from root to the hips along the root->chest direction.
  double drop = 0;
  const double* root = at(pose, J::kRoot);
  const double* chest = at(pose, J::kChest);
  const double spine_len = d(J::kRoot, J::kChest);
  if (spine_len > 0) {
    double mean_drop = 0;
    for (J hip : {J::kLeftHip, J::kRightHip}) {
      const double* h = at(pose, hip);
      double dot = 0;
      for (int k = 0; k < 3; ++k) dot += (h[k] - root[k]) * (chest[k] - root[k]);
      mean_drop += std::max(0.0, -dot / spine_len) * 0.5;
    }
    drop = mean_drop;
  }
  return legs + trunk + drop;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// Signed direction index: 0 +X, 1 -X, 2 +Y, 3 -Y, 4 +Z, 5 -Z.
double along(const double* p, int direction) { return (direction % 2 ? -1 : 1) * p[direction / 2]; }

// The floor plane of the file is up = 0: nothing goes clearly below it and
// something comes near it (a foot, or a body lying down).
bool floor_consistent(const double* positions, size_t frames, int direction, double height) {
  double lowest = 1e300;
  for (size_t i = 0; i < frames * kCanonicalJointCount; ++i) lowest = std::min(lowest, along(positions + i * 3, direction));
  return lowest >= -0.05 * height && lowest <= 0.25 * height;
}

// See the header: +Y when the floor is consistent with it, else the
// floor-consistent direction the body extends along most, else the head
// direction with a 1.5x preference for Y.
int choose_up_direction(const double* positions, size_t frames, double height) {
  double extent[6] = {0, 0, 0, 0, 0, 0};  // mean (head - mid-ankle) along each direction
  for (size_t f = 0; f < frames; ++f) {
    const double* pose = positions + f * kCanonicalJointCount * 3;
    for (int d = 0; d < 6; ++d) {
      extent[d] += (along(at(pose, J::kHead), d) -
                    0.5 * (along(at(pose, J::kLeftAnkle), d) + along(at(pose, J::kRightAnkle), d))) / frames;
    }
  }
  if (floor_consistent(positions, frames, 2, height)) return 2;
  int best = -1;
  for (int d = 0; d < 6; ++d) {
    if (extent[d] > 0.3 * height && floor_consistent(positions, frames, d, height) &&
        (best < 0 || extent[d] > extent[best])) {
      best = d;
    }
  }
  if (best >= 0) return best;
  const int other = std::abs(extent[0]) > std::abs(extent[4]) ? 0 : 4;
  const int axis = std::abs(extent[other]) > 1.5 * std::abs(extent[2]) ? other : 2;
  return extent[axis] >= 0 ? axis : axis + 1;
}

void choose_up_axis(const double* positions, size_t frames, double height, BodyScale* scale) {
  // Proper rotations (det +1) taking each direction to +Y.
  static constexpr std::array<double, 9> kRotations[6] = {
      {0, -1, 0, 1, 0, 0, 0, 0, 1}, {0, 1, 0, -1, 0, 0, 0, 0, 1},  // +X, -X
      {1, 0, 0, 0, 1, 0, 0, 0, 1},  {-1, 0, 0, 0, -1, 0, 0, 0, 1}, // +Y, -Y
      {1, 0, 0, 0, 0, 1, 0, -1, 0}, {1, 0, 0, 0, 0, -1, 0, 1, 0}}; // +Z, -Z
  static constexpr const char* kNames[6] = {"+X", "-X", "+Y", "-Y", "+Z", "-Z"};
  const int direction = choose_up_direction(positions, frames, height);
  scale->to_y_up = kRotations[direction];
  std::memcpy(scale->up_axis_name, kNames[direction], 3);
}

void choose_units(double height_units, double file_metres_per_unit, BodyScale* scale) {
  scale->height_units = height_units;
  if (file_metres_per_unit > 0 && std::isfinite(file_metres_per_unit)) {
    scale->metres_per_unit = file_metres_per_unit;
  } else {
    double best = 0, best_error = 1e300;
    for (const KnownUnit& unit : kKnownUnits) {
      const double h = height_units * unit.metres;
      if (h < kMinPlausibleHeight || h > kMaxPlausibleHeight) continue;
      const double error = std::abs(std::log(h / kPriorHeightMetres));
      if (error < best_error) best = unit.metres, best_error = error;
    }
    scale->metres_inferred_from_prior = best == 0;
    scale->metres_per_unit = best > 0 ? best : kPriorHeightMetres / height_units;
  }
  scale->height_m = height_units * scale->metres_per_unit;
}

}  // namespace

void canonical_positions(const io::Motion& motion, const JointMapping& mapping, std::uint64_t frame,
                         double* world_scratch, double* out) {
  forward_kinematics(motion, frame, world_scratch, nullptr);
  for (int c = 0; c < kCanonicalJointCount; ++c) {
    const double* p = world_scratch + static_cast<size_t>(mapping.joint_index[c]) * 3;
    out[c * 3] = p[0], out[c * 3 + 1] = p[1], out[c * 3 + 2] = p[2];
  }
}

Result<BodyScale> estimate_body_scale_from_samples(const double* positions, size_t frames,
                                                   double file_metres_per_unit, std::string_view source_name) {
  if (frames == 0) return Status::InvalidArgument(std::string(source_name) + ": no frames to measure the skeleton");
  std::vector<double> lengths(frames);
  for (size_t f = 0; f < frames; ++f) {
    const double* pose = positions + f * kCanonicalJointCount * 3;
    for (int k = 0; k < kCanonicalJointCount * 3; ++k) {
      if (!std::isfinite(pose[k])) {
        return Status::InvalidArgument(std::string(source_name) + ": joint positions are not finite");
      }
    }
    lengths[f] = chain_length(pose);
  }
  const double height_units = median(std::move(lengths)) / kHeightFromChain;
  if (!(height_units > 0) || !std::isfinite(height_units)) {
    return Status::InvalidArgument(std::string(source_name) + ": skeleton has zero size (canonical joints coincide)");
  }
  BodyScale scale;
  choose_up_axis(positions, frames, height_units, &scale);
  choose_units(height_units, file_metres_per_unit, &scale);
  return scale;
}

Result<BodyScale> estimate_body_scale(const io::Motion& motion, const JointMapping& mapping,
                                      std::string_view source_name) {
  const size_t frames = static_cast<size_t>(std::min<std::uint64_t>(motion.frame_count, kMaxSampleFrames));
  std::vector<double> world(motion.joints.size() * 3);
  std::vector<double> samples(frames * kCanonicalJointCount * 3);
  for (size_t i = 0; i < frames; ++i) {
    const std::uint64_t frame = frames > 1 ? (motion.frame_count - 1) * i / (frames - 1) : 0;
    canonical_positions(motion, mapping, frame, world.data(), samples.data() + i * kCanonicalJointCount * 3);
  }
  return estimate_body_scale_from_samples(samples.data(), frames, motion.metres_per_unit, source_name);
}

}  // namespace mocapdb::skeleton
