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

void choose_up_axis(const double* positions, size_t frames, BodyScale* scale) {
  double up[3] = {0, 0, 0};
  for (size_t f = 0; f < frames; ++f) {
    const double* pose = positions + f * kCanonicalJointCount * 3;
    for (int k = 0; k < 3; ++k) {
      up[k] += at(pose, J::kHead)[k] - 0.5 * (at(pose, J::kLeftAnkle)[k] + at(pose, J::kRightAnkle)[k]);
    }
  }
  const int other = std::abs(up[0]) > std::abs(up[2]) ? 0 : 2;
  const int axis = std::abs(up[other]) > 1.5 * std::abs(up[1]) ? other : 1;
  const bool negative = up[axis] < 0;
  // Proper rotations (det +1) taking the detected up direction to +Y.
  static constexpr std::array<double, 9> kPosY{1, 0, 0, 0, 1, 0, 0, 0, 1}, kNegY{-1, 0, 0, 0, -1, 0, 0, 0, 1},
      kPosZ{1, 0, 0, 0, 0, 1, 0, -1, 0}, kNegZ{1, 0, 0, 0, 0, -1, 0, 1, 0}, kPosX{0, -1, 0, 1, 0, 0, 0, 0, 1},
      kNegX{0, 1, 0, -1, 0, 0, 0, 0, 1};
  const char* names[3][2] = {{"+X", "-X"}, {"+Y", "-Y"}, {"+Z", "-Z"}};
  const std::array<double, 9>* rotations[3][2] = {{&kPosX, &kNegX}, {&kPosY, &kNegY}, {&kPosZ, &kNegZ}};
  scale->to_y_up = *rotations[axis][negative];
  std::memcpy(scale->up_axis_name, names[axis][negative], 3);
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
  choose_up_axis(positions, frames, &scale);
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
