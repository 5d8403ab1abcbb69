// Test helpers: io::Motion skeletons and frames built by hand, a synthetic
// walking humanoid, and whole-clip rigid transforms.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <numbers>
#include <string>
#include <utility>
#include <vector>

#include "engine/io/motion.h"

namespace mocapdb::testing {

inline constexpr io::Channel kXp = io::Channel::kXposition, kYp = io::Channel::kYposition,
                             kZp = io::Channel::kZposition, kXr = io::Channel::kXrotation,
                             kYr = io::Channel::kYrotation, kZr = io::Channel::kZrotation;

class MotionBuilder {
 public:
  // Adds a joint; returns its index. `parent` is -1 only for the first joint.
  int joint(std::string name, int parent, std::array<double, 3> offset, std::vector<io::Channel> channels = {}) {
    io::JointDef def;
    def.name = std::move(name);
    def.parent = parent;
    def.offset = offset;
    def.channels = std::move(channels);
    def.channel_begin = motion_.channel_count;
    motion_.channel_count += static_cast<std::uint32_t>(def.channels.size());
    motion_.joints.push_back(std::move(def));
    return static_cast<int>(motion_.joints.size()) - 1;
  }
  int find(const std::string& name) const {
    for (size_t i = 0; i < motion_.joints.size(); ++i) {
      if (motion_.joints[i].name == name) return static_cast<int>(i);
    }
    return -1;
  }
  io::JointDef& def(int j) { return motion_.joints[j]; }
  // Appends one frame row (channel_count values).
  MotionBuilder& frame(const std::vector<double>& row) {
    motion_.values.insert(motion_.values.end(), row.begin(), row.end());
    ++motion_.frame_count;
    return *this;
  }
  io::Motion build(double frame_time = 1.0 / 30) {
    motion_.frame_time = frame_time;
    return motion_;
  }

 private:
  io::Motion motion_;
};

// A channel-less skeleton from (name, parent name) pairs, parents first; the
// first pair is the root (its parent name is ignored). Offsets are (0, 1, 0)
// so that every bone has a length; one frame of no channels.
inline io::Motion skeleton_from(std::initializer_list<std::pair<const char*, const char*>> joints) {
  MotionBuilder b;
  bool first = true;
  for (const auto& [name, parent] : joints) {
    b.joint(name, first ? -1 : b.find(parent), {0, first ? 0.0 : 1.0, 0});
    first = false;
  }
  b.frame({});
  return b.build();
}

// Parameters of the synthetic walker (cm, degrees, seconds).
struct WalkerOptions {
  int frames = 90;
  double fps = 30;
  double speed = 120;        // cm/s along the facing direction (negative: walking back)
  double side_speed = 0;     // cm/s towards the character's left
  double yaw_rate = 0;       // degrees/s about +Y (positive turns left)
  double stride_hz = 1.0;    // leg swing frequency
  double scale = 1.0;        // multiplies every length (a smaller or larger person)
};

// A 17-joint humanoid (cmu_bvh names: Hips, Chest, Neck, Head, LeftShoulder,
// LeftElbow, LeftWrist, ..., LeftHip, LeftKnee, LeftAnkle, ... and a
// LeftCollar) facing +Z with its left at +X, Y up, ~178 cm tall (x scale).
// The root has 6 channels Xp Yp Zp Zr Xr Yr, every other joint Zr Xr Yr.
inline io::Motion synthetic_walker(const WalkerOptions& o) {
  MotionBuilder b;
  const double s = o.scale;
  std::vector<io::Channel> rot = {kZr, kXr, kYr};
  b.joint("Hips", -1, {0, 0, 0}, {kXp, kYp, kZp, kZr, kXr, kYr});
  b.joint("Chest", b.find("Hips"), {0, 25 * s, 0}, rot);
  b.joint("Neck", b.find("Chest"), {0, 25 * s, 0}, rot);
  b.joint("Head", b.find("Neck"), {0, 12 * s, 0}, rot);
  for (int side = 0; side < 2; ++side) {
    const std::string L = side == 0 ? "Left" : "Right";
    const double x = side == 0 ? 1 : -1;
    b.joint(L + "Collar", b.find("Chest"), {4 * x * s, 18 * s, 0}, rot);
    b.joint(L + "Shoulder", b.find(L + "Collar"), {14 * x * s, 2 * s, 0}, rot);
    b.joint(L + "Elbow", b.find(L + "Shoulder"), {0, -28 * s, 0}, rot);
    b.joint(L + "Wrist", b.find(L + "Elbow"), {0, -25 * s, 0}, rot);
    b.joint(L + "Hip", b.find("Hips"), {9 * x * s, -5 * s, 0}, rot);
    b.joint(L + "Knee", b.find(L + "Hip"), {0, -44 * s, 0}, rot);
    b.joint(L + "Ankle", b.find(L + "Knee"), {0, -42 * s, 0}, rot);
  }
  io::Motion m = b.build(1.0 / o.fps);
  m.frame_count = static_cast<std::uint64_t>(o.frames);
  m.values.assign(m.frame_count * m.channel_count, 0.0);
  double x = 0, z = 0;
  for (int f = 0; f < o.frames; ++f) {
    const double t = f / o.fps;
    const double yaw = o.yaw_rate * t;
    const double yaw_rad = yaw * std::numbers::pi / 180;
    if (f > 0) {  // integrate the body-frame velocity in the world
      const double dt = 1 / o.fps;
      x += (o.speed * std::sin(yaw_rad) + o.side_speed * std::cos(yaw_rad)) * dt * s;
      z += (o.speed * std::cos(yaw_rad) - o.side_speed * std::sin(yaw_rad)) * dt * s;
    }
    double* row = m.values.data() + f * m.channel_count;
    const double swing = 25 * std::sin(2 * std::numbers::pi * o.stride_hz * t);
    row[0] = x, row[1] = 99 * s + 2 * s * std::cos(4 * std::numbers::pi * o.stride_hz * t), row[2] = z;
    row[5] = yaw;  // root Yrotation (channels Zr Xr Yr follow Xp Yp Zp)
    auto set_x = [&](const std::string& name, double degrees) {
      row[m.joints[b.find(name)].channel_begin + 1] = degrees;  // Xrotation is the 2nd rotation channel
    };
    set_x("LeftHip", -swing);
    set_x("RightHip", swing);
    set_x("LeftKnee", 20 + 15 * std::sin(2 * std::numbers::pi * o.stride_hz * t + 1));
    set_x("RightKnee", 20 + 15 * std::sin(2 * std::numbers::pi * o.stride_hz * t + 1 + std::numbers::pi));
    set_x("LeftShoulder", swing * 0.8);
    set_x("RightShoulder", -swing * 0.8);
    set_x("LeftElbow", -20);
    set_x("RightElbow", -20);
  }
  return m;
}

// The clip under a rigid transform: rotation by `yaw_degrees` about +Y, then a
// horizontal shift (dx, dz), applied through a new parent of the root joint
// (channels Xp Zp Yr), so forward kinematics does the work.
inline io::Motion with_rigid_transform(const io::Motion& in, double yaw_degrees, double dx, double dz) {
  io::Motion out = in;
  io::JointDef wrapper;
  wrapper.name = "rigid_transform";
  wrapper.channels = {kXp, kZp, kYr};
  out.joints.insert(out.joints.begin(), wrapper);
  for (size_t j = 1; j < out.joints.size(); ++j) {
    out.joints[j].parent += 1;
    if (j == 1) out.joints[j].parent = 0;
    out.joints[j].channel_begin += 3;
  }
  out.channel_count = in.channel_count + 3;
  out.values.clear();
  for (std::uint64_t f = 0; f < in.frame_count; ++f) {
    out.values.insert(out.values.end(), {dx, dz, yaw_degrees});
    out.values.insert(out.values.end(), in.frame(f), in.frame(f) + in.channel_count);
  }
  return out;
}

}  // namespace mocapdb::testing
