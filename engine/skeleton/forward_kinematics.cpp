#include "engine/skeleton/forward_kinematics.h"

#include <cmath>
#include <numbers>
#include <string>
#include <vector>

namespace mocapdb::skeleton {
namespace {

constexpr double kDegToRad = std::numbers::pi / 180.0;
constexpr double kIdentity[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};

// out = a * b for row-major 3x3; out must not alias a or b.
inline void mat_mul(const double* a, const double* b, double* out) {
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) {
      out[r * 3 + c] = a[r * 3] * b[c] + a[r * 3 + 1] * b[3 + c] + a[r * 3 + 2] * b[6 + c];
    }
  }
}

// out = a * b^T.
inline void mat_mul_transposed(const double* a, const double* b, double* out) {
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) {
      out[r * 3 + c] = a[r * 3] * b[c * 3] + a[r * 3 + 1] * b[c * 3 + 1] + a[r * 3 + 2] * b[c * 3 + 2];
    }
  }
}

// m = m * R_axis(angle): only the two columns other than `axis` change.
inline void post_rotate(double* m, int axis, double degrees) {
  const double s = std::sin(degrees * kDegToRad), c = std::cos(degrees * kDegToRad);
  const int a = (axis + 1) % 3, b = (axis + 2) % 3;  // right-handed cyclic pair
  for (int r = 0; r < 3; ++r) {
    const double ma = m[r * 3 + a], mb = m[r * 3 + b];
    m[r * 3 + a] = ma * c + mb * s;
    m[r * 3 + b] = -ma * s + mb * c;
  }
}

bool is_identity(const std::array<double, 9>& m) {
  for (int i = 0; i < 9; ++i) {
    if (m[i] != kIdentity[i]) return false;
  }
  return true;
}

// Local rotation and translation of `joint` for one channel row.
void local_transform(const io::JointDef& joint, const double* row, double* rotation, double* translation) {
  double r[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  translation[0] = joint.offset[0];
  translation[1] = joint.offset[1];
  translation[2] = joint.offset[2];
  const double* values = row + joint.channel_begin;
  for (size_t i = 0; i < joint.channels.size(); ++i) {
    const int code = static_cast<int>(joint.channels[i]);
    if (code < 3) {
      translation[code] = values[i];
    } else {
      post_rotate(r, code - 3, values[i]);
    }
  }
  if (is_identity(joint.pre_rotation)) {
    for (int i = 0; i < 9; ++i) rotation[i] = r[i];
    return;
  }
  double cr[9];
  mat_mul(joint.pre_rotation.data(), r, cr);
  mat_mul_transposed(cr, joint.pre_rotation.data(), rotation);
}

bool finite_all(const double* v, size_t n) {
  for (size_t i = 0; i < n; ++i) {
    if (!std::isfinite(v[i])) return false;
  }
  return true;
}

}  // namespace

Status validate_motion(const io::Motion& motion, std::string_view source_name) {
  auto bad = [&](const std::string& what) { return Status::InvalidArgument(std::string(source_name) + ": " + what); };
  if (motion.joints.empty()) return bad("skeleton has no joints");
  if (motion.frame_count == 0) return bad("motion has no frames");
  if (!(motion.frame_time > 0) || !std::isfinite(motion.frame_time)) return bad("frame time must be positive");
  if (motion.channel_count > 0 && motion.frame_count > motion.values.size() / motion.channel_count) {
    return bad("frame data shorter than frame_count x channel_count");
  }
  if (motion.values.size() != motion.frame_count * motion.channel_count) {
    return bad("frame data size " + std::to_string(motion.values.size()) + " != frame_count x channel_count");
  }
  for (size_t j = 0; j < motion.joints.size(); ++j) {
    const io::JointDef& joint = motion.joints[j];
    const std::string where = "joint \"" + joint.name + "\": ";
    if (j == 0 ? joint.parent != -1 : (joint.parent < 0 || joint.parent >= static_cast<int32_t>(j))) {
      return bad(where + "parent index " + std::to_string(joint.parent) + " breaks parents-first order");
    }
    if (joint.channels.size() > motion.channel_count ||
        joint.channel_begin > motion.channel_count - joint.channels.size()) {
      return bad(where + "channels outside the frame row");
    }
    for (io::Channel c : joint.channels) {
      if (static_cast<int>(c) > static_cast<int>(io::Channel::kZrotation)) return bad(where + "unknown channel code");
    }
    if (!finite_all(joint.offset.data(), 3) || !finite_all(joint.pre_rotation.data(), 9)) {
      return bad(where + "offset or axis is not finite");
    }
  }
  return Status::OK();
}

void forward_kinematics_row(const io::Motion& motion, const double* channels, double* world_positions,
                            double* world_rotations) {
  thread_local std::vector<double> scratch;
  const size_t n = motion.joints.size();
  double* rotations = world_rotations;
  if (rotations == nullptr) {
    if (scratch.size() < n * 9) scratch.resize(n * 9);
    rotations = scratch.data();
  }
  for (size_t j = 0; j < n; ++j) {
    const io::JointDef& joint = motion.joints[j];
    double local_rotation[9], t[3];
    local_transform(joint, channels, local_rotation, t);
    double* g = rotations + j * 9;
    double* p = world_positions + j * 3;
    if (joint.parent < 0) {
      for (int i = 0; i < 9; ++i) g[i] = local_rotation[i];
      p[0] = t[0], p[1] = t[1], p[2] = t[2];
      continue;
    }
    const double* gp = rotations + joint.parent * 9;
    const double* pp = world_positions + joint.parent * 3;
    for (int r = 0; r < 3; ++r) p[r] = pp[r] + gp[r * 3] * t[0] + gp[r * 3 + 1] * t[1] + gp[r * 3 + 2] * t[2];
    mat_mul(gp, local_rotation, g);
  }
}

void forward_kinematics(const io::Motion& motion, std::uint64_t frame, double* world_positions,
                        double* world_rotations) {
  forward_kinematics_row(motion, motion.frame(frame), world_positions, world_rotations);
}

}  // namespace mocapdb::skeleton
