// Features on synthetic clips: frame counts, invariances (yaw, translation,
// scale, up axis, mirror), the root velocity semantics, finiteness, errors.
#include <doctest/doctest.h>

#include <cmath>
#include <numbers>

#include "engine/features/features.h"
#include "engine/skeleton/skeleton.h"
#include "skeleton/motion_builder.h"

using namespace mocapdb;
using namespace mocapdb::testing;
using features::kFeatureDim;
using J = skeleton::CanonicalJoint;

namespace {

features::ClipFeatures features_of(const io::Motion& m, double fps = 10) {
  auto map = skeleton::map_to_canonical(m, "synthetic");
  REQUIRE_MESSAGE(map.ok(), map.status().ToString());
  features::FeatureOptions options;
  options.fps = fps;
  auto f = features::compute_features(m, *map, options);
  REQUIRE_MESSAGE(f.ok(), f.status().ToString());
  return std::move(*f);
}

float slot(const features::ClipFeatures& f, uint32_t frame, int group_offset, J joint, int axis) {
  return f.values[size_t{frame} * kFeatureDim + group_offset + skeleton::index_of(joint) * 3 + axis];
}

// Mean of a slot over the interior frames (the ends use one-sided differences).
double mean_slot(const features::ClipFeatures& f, int group_offset, J joint, int axis) {
  double sum = 0;
  for (uint32_t t = 1; t + 1 < f.frames; ++t) sum += slot(f, t, group_offset, joint, axis);
  return sum / (f.frames - 2);
}

void check_all_close(const features::ClipFeatures& a, const features::ClipFeatures& b, double tolerance) {
  REQUIRE(a.frames == b.frames);
  double worst = 0;
  for (size_t i = 0; i < a.values.size(); ++i) worst = std::max(worst, std::abs(double(a.values[i]) - b.values[i]));
  CHECK(worst <= tolerance);
}

bool all_finite(const features::ClipFeatures& f) {
  for (float v : f.values) {
    if (!std::isfinite(v)) return false;
  }
  return true;
}

// A new parent joint with one fixed rotation (e.g. Xrotation 90 makes a Y-up clip Z-up).
io::Motion with_fixed_parent_rotation(const io::Motion& in, io::Channel axis, double degrees) {
  io::Motion out = in;
  io::JointDef wrapper;
  wrapper.name = "axis_change";
  wrapper.channels = {axis};
  out.joints.insert(out.joints.begin(), wrapper);
  for (size_t j = 1; j < out.joints.size(); ++j) {
    out.joints[j].parent = j == 1 ? 0 : out.joints[j].parent + 1;
    out.joints[j].channel_begin += 1;
  }
  out.channel_count += 1;
  out.values.clear();
  for (uint64_t f = 0; f < in.frame_count; ++f) {
    out.values.push_back(degrees);
    out.values.insert(out.values.end(), in.frame(f), in.frame(f) + in.channel_count);
  }
  return out;
}

}  // namespace

TEST_CASE("resampling gives floor(duration * fps) + 1 frames") {
  io::Motion m = synthetic_walker({.frames = 90, .fps = 30});  // 89 / 30 s
  CHECK(features_of(m, 10).frames == 30);
  CHECK(features_of(m, 30).frames == 90);
  CHECK(features_of(m, 60).frames == 179);
  CHECK(features_of(synthetic_walker({.frames = 121, .fps = 120}), 10).frames == 11);
  // 30 fps files state 0.0333333 s: 128 frames must still give 43 frames at 10 fps.
  io::Motion bandai_like = synthetic_walker({.frames = 128, .fps = 30});
  bandai_like.frame_time = 0.0333333;
  CHECK(features_of(bandai_like, 10).frames == 43);
}

TEST_CASE("resampling interpolates positions linearly between source frames") {
  io::Motion m = synthetic_walker({.frames = 3, .fps = 1, .speed = 0});
  // Frame 1 moves the whole body 10 cm sideways... in the heading frame that is
  // lateral root velocity only; check the position features at 2 fps match the
  // midpoint of frames 0 and 1 for a joint that moves.
  const auto at1 = features_of(m, 1);
  const auto at2 = features_of(m, 2);
  REQUIRE(at2.frames == 5);
  for (int k = 0; k < 48; ++k) {
    const float expected = 0.5f * (at1.values[k] + at1.values[kFeatureDim + k]);
    CHECK(at2.values[kFeatureDim + k] == doctest::Approx(expected).epsilon(0.02).scale(0.02));
  }
}

TEST_CASE("features are invariant to the clip's yaw and horizontal position") {
  io::Motion walk = synthetic_walker({.frames = 90, .speed = 110, .yaw_rate = 20});
  const auto base = features_of(walk);
  for (double yaw : {90.0, -135.0, 180.0}) {
    const auto moved = features_of(with_rigid_transform(walk, yaw, 350, -120));
    check_all_close(base, moved, 2e-5);
  }
  // Control: the comparison does see a real change (a slightly faster turn).
  const auto other = features_of(synthetic_walker({.frames = 90, .speed = 110, .yaw_rate = 25}));
  double worst = 0;
  for (size_t i = 0; i < base.values.size(); ++i) worst = std::max(worst, std::abs(double(base.values[i]) - other.values[i]));
  CHECK(worst > 1e-2);
}

TEST_CASE("features are invariant to body size (x0.8) and the length unit") {
  const auto base = features_of(synthetic_walker({.frames = 60}));
  const auto small = features_of(synthetic_walker({.frames = 60, .scale = 0.8}));
  check_all_close(base, small, 2e-5);
  CHECK(base.metres_per_unit == 0.01);
  CHECK(base.height_m == doctest::Approx(1.78).epsilon(0.03));
  CHECK(small.height_m == doctest::Approx(0.8 * base.height_m).epsilon(1e-6));
}

TEST_CASE("a Z-up file gives the same features as its Y-up original") {
  io::Motion walk = synthetic_walker({.frames = 60, .yaw_rate = -15});
  const auto base = features_of(walk);
  io::Motion z_up = with_fixed_parent_rotation(walk, kXr, 90);  // +Y -> +Z
  auto map = skeleton::map_to_canonical(z_up, "z_up");
  REQUIRE(map.ok());
  auto scale = skeleton::estimate_body_scale(z_up, *map, "z_up");
  REQUIRE(scale.ok());
  CHECK(std::string(scale->up_axis_name) == "+Z");
  check_all_close(base, features_of(z_up), 2e-5);
}

TEST_CASE("root velocity slots: forward, back, sideways, turning") {
  using features::kVelocityOffset;
  const double height_cm = features_of(synthetic_walker({.frames = 2})).height_m * 100;
  const auto forward = features_of(synthetic_walker({.speed = 120}));
  CHECK(mean_slot(forward, kVelocityOffset, J::kRoot, 2) == doctest::Approx(120 / height_cm).epsilon(0.01));
  CHECK(std::abs(mean_slot(forward, kVelocityOffset, J::kRoot, 0)) < 1e-3);
  CHECK(std::abs(mean_slot(forward, kVelocityOffset, J::kRoot, 1)) < 1e-3);

  const auto back = features_of(synthetic_walker({.speed = -80}));
  CHECK(mean_slot(back, kVelocityOffset, J::kRoot, 2) == doctest::Approx(-80 / height_cm).epsilon(0.01));

  const auto left = features_of(synthetic_walker({.speed = 0, .side_speed = 50}));
  CHECK(mean_slot(left, kVelocityOffset, J::kRoot, 0) == doctest::Approx(50 / height_cm).epsilon(0.01));
  const auto right = features_of(synthetic_walker({.speed = 0, .side_speed = -50}));
  CHECK(mean_slot(right, kVelocityOffset, J::kRoot, 0) == doctest::Approx(-50 / height_cm).epsilon(0.01));

  const auto turn_left = features_of(synthetic_walker({.speed = 100, .yaw_rate = 45}));
  CHECK(mean_slot(turn_left, kVelocityOffset, J::kRoot, 1) == doctest::Approx(45 * std::numbers::pi / 180).epsilon(0.01));
  // Turning while walking forward: the velocity stays "forward" in the heading frame.
  CHECK(mean_slot(turn_left, kVelocityOffset, J::kRoot, 2) == doctest::Approx(100 / height_cm).epsilon(0.02));
  const auto turn_right = features_of(synthetic_walker({.speed = 100, .yaw_rate = -45}));
  CHECK(mean_slot(turn_right, kVelocityOffset, J::kRoot, 1) == doctest::Approx(-45 * std::numbers::pi / 180).epsilon(0.01));
}

TEST_CASE("pose slots: root height, upright trunk, bone directions, left is +x") {
  using features::kAngleOffset;
  using features::kPositionOffset;
  const auto f = features_of(synthetic_walker({.frames = 31, .speed = 0, .stride_hz = 0}));  // standing still
  const double h_cm = f.height_m * 100;
  CHECK(slot(f, 5, kPositionOffset, J::kRoot, 0) == doctest::Approx(101 / h_cm).epsilon(1e-3));  // 99 + 2 cm bob
  CHECK(slot(f, 5, kPositionOffset, J::kRoot, 2) == doctest::Approx(1.0).epsilon(1e-5));         // upright trunk
  CHECK(slot(f, 5, kPositionOffset, J::kLeftShoulder, 0) > 0.05);                                 // left is +x
  CHECK(slot(f, 5, kPositionOffset, J::kRightShoulder, 0) < -0.05);
  CHECK(slot(f, 5, kAngleOffset, J::kChest, 1) == doctest::Approx(1.0).epsilon(1e-5));  // spine points up
  CHECK(slot(f, 5, kAngleOffset, J::kRoot, 2) == doctest::Approx(1.0).epsilon(1e-5));   // trunk faces +z
  for (int k = 0; k < kFeatureDim; ++k) {
    if (k >= features::kVelocityOffset) CHECK(std::abs(f.values[5 * kFeatureDim + k]) < 1e-4);  // not moving
  }
}

TEST_CASE("mirroring swaps left and right and negates x (and the yaw rate)") {
  io::Motion walk = synthetic_walker({.frames = 45, .speed = 90, .side_speed = 20, .yaw_rate = 30});
  auto map = skeleton::map_to_canonical(walk, "walk");
  REQUIRE(map.ok());
  auto scale = skeleton::estimate_body_scale(walk, *map, "walk");
  REQUIRE(scale.ok());
  const uint32_t frames = static_cast<uint32_t>(walk.frame_count);
  std::vector<double> world(walk.joints.size() * 3), pos(frames * 48), mirrored(frames * 48);
  for (uint32_t t = 0; t < frames; ++t) {
    skeleton::canonical_positions(walk, *map, t, world.data(), pos.data() + t * 48);
    for (int j = 0; j < 16; ++j) {
      const int m = skeleton::index_of(skeleton::mirror_joint(skeleton::joint_at(j)));
      for (int c = 0; c < 3; ++c) mirrored[t * 48 + j * 3 + c] = (c == 0 ? -1 : 1) * pos[t * 48 + m * 3 + c];
    }
  }
  std::vector<float> a(frames * kFeatureDim), b(frames * kFeatureDim);
  features::features_from_positions(pos.data(), frames, 30, scale->height_units, a.data());
  features::features_from_positions(mirrored.data(), frames, 30, scale->height_units, b.data());
  double worst = 0;
  for (uint32_t t = 0; t < frames; ++t) {
    for (int g = 0; g < 3; ++g) {
      for (int j = 0; j < 16; ++j) {
        const int m = skeleton::index_of(skeleton::mirror_joint(skeleton::joint_at(j)));
        for (int c = 0; c < 3; ++c) {
          const bool root_slot = j == 0;
          double sign = c == 0 ? -1 : 1;
          if (g == 0 && root_slot) sign = 1;             // heights and uprightness
          if (g == 2 && root_slot && c == 1) sign = -1;  // yaw rate
          const double expected = sign * a[t * kFeatureDim + g * 48 + m * 3 + c];
          const double error = std::abs(expected - b[t * kFeatureDim + g * 48 + j * 3 + c]);
          CHECK_MESSAGE(error < 1e-5, "frame " << t << " group " << g << " joint " << j << " axis " << c);
          worst = std::max(worst, error);
        }
      }
    }
  }
  CHECK(worst < 1e-5);
}

TEST_CASE("degenerate input stays finite: one frame, zero-length bones, lying flat") {
  const auto one = features_of(synthetic_walker({.frames = 1}));
  CHECK(one.frames == 1);
  CHECK(all_finite(one));
  for (int k = features::kVelocityOffset; k < kFeatureDim; ++k) CHECK(one.values[k] == 0);

  io::Motion collapsed = synthetic_walker({.frames = 20});
  for (auto& joint : collapsed.joints) {
    if (joint.name == "Chest" || joint.name == "LeftElbow" || joint.name == "RightCollar") joint.offset = {0, 0, 0};
  }
  CHECK(all_finite(features_of(collapsed)));

  // Lying on the back (Xrotation -90 on the root): hips and shoulders still
  // give a heading; the trunk normal points up.
  io::Motion lying = synthetic_walker({.frames = 20, .speed = 0, .stride_hz = 0});
  for (uint64_t f = 0; f < lying.frame_count; ++f) {
    lying.values[f * lying.channel_count + 1] = 15;   // root 15 cm above the floor
    lying.values[f * lying.channel_count + 4] = -90;  // root Xrotation
  }
  auto lying_map = skeleton::map_to_canonical(lying, "lying");
  REQUIRE(lying_map.ok());
  auto lying_scale = skeleton::estimate_body_scale(lying, *lying_map, "lying");
  REQUIRE(lying_scale.ok());
  CHECK(std::string(lying_scale->up_axis_name) == "+Y");  // lying all clip long does not flip a Y-up file
  const auto flat = features_of(lying);
  CHECK(all_finite(flat));
  CHECK(slot(flat, 3, features::kAngleOffset, J::kRoot, 1) == doctest::Approx(1.0).epsilon(1e-4));
}

TEST_CASE("a heading that cannot be measured is carried over from the neighbouring frames") {
  // Frames 10-19 lie on the left side (root Zrotation 90): left-right is vertical.
  io::Motion m = synthetic_walker({.frames = 30, .fps = 10, .speed = 0, .stride_hz = 0});
  for (uint64_t f = 10; f < 20; ++f) {
    m.values[f * m.channel_count + 1] = 20;
    m.values[f * m.channel_count + 3] = 90;
  }
  const auto f = features_of(m, 10);
  CHECK(all_finite(f));
  // No heading change is invented: the yaw rate stays zero throughout.
  for (uint32_t t = 0; t < f.frames; ++t) CHECK(slot(f, t, features::kVelocityOffset, J::kRoot, 1) == 0.0f);
}

TEST_CASE("compute_features rejects bad input with a clear error") {
  io::Motion walk = synthetic_walker({.frames = 10});
  auto map = skeleton::map_to_canonical(walk, "walk");
  REQUIRE(map.ok());
  features::FeatureOptions options;
  options.fps = 0;
  CHECK(features::compute_features(walk, *map, options).status().IsInvalidArgument());
  options.fps = 1e9;
  CHECK(features::compute_features(walk, *map, options).status().IsInvalidArgument());
  options.fps = 10;
  options.angle_weight = -1;
  CHECK(features::compute_features(walk, *map, options).status().IsInvalidArgument());
  options.angle_weight = std::nanf("");
  CHECK(features::compute_features(walk, *map, options).status().IsInvalidArgument());
  options.angle_weight = 1;

  io::Motion nan_value = walk;
  nan_value.values[5 * nan_value.channel_count + 7] = std::nan("");
  auto r = features::compute_features(nan_value, *map, options);
  REQUIRE_FALSE(r.ok());
  CHECK(r.status().message().find("not finite") != std::string::npos);

  io::Motion slow = walk;
  slow.frame_time = 1e7;  // 10 frames of 116 days each: must not allocate for them
  CHECK(features::compute_features(slow, *map, options).status().IsInvalidArgument());

  skeleton::JointMapping bad_map = *map;
  bad_map.joint_index[3] = 999;
  CHECK(features::compute_features(walk, bad_map, options).status().IsInvalidArgument());

  io::Motion point = synthetic_walker({.frames = 3});
  for (auto& joint : point.joints) joint.offset = {0, 0, 0};
  CHECK(features::compute_features(point, *map, options).status().IsInvalidArgument());
}

namespace {

// Range (max - min) over the clip of one feature slot.
float slot_range(const features::ClipFeatures& f, int slot) {
  float lo = INFINITY, hi = -INFINITY;
  for (uint32_t t = 0; t < f.frames; ++t) {
    lo = std::min(lo, f.values[size_t{t} * kFeatureDim + slot]);
    hi = std::max(hi, f.values[size_t{t} * kFeatureDim + slot]);
  }
  return hi - lo;
}

features::ClipFeatures features_with(const io::Motion& m, bool smooth) {
  auto map = skeleton::map_to_canonical(m, "synthetic");
  REQUIRE(map.ok());
  features::FeatureOptions options;
  options.fps = 10;
  options.smooth = smooth;
  auto f = features::compute_features(m, *map, options);
  REQUIRE_MESSAGE(f.ok(), f.status().ToString());
  return std::move(f).value();
}

}  // namespace

TEST_CASE("smooth: box resampling averages out motion faster than the output rate") {
  // Ankle forward position, root-relative.
  const int slot = features::kPositionOffset + skeleton::index_of(J::kLeftAnkle) * 3 + 2;
  // A 7.5 Hz leg swing sampled at 30 fps (4 frames per period) read at 10 fps:
  // point sampling aliases it to a full-amplitude 2.5 Hz swing; the 3-frame
  // box keeps a third of it (phases -90, 0, +90 degrees).
  const io::Motion fast = synthetic_walker({.frames = 90, .stride_hz = 7.5});
  const features::ClipFeatures point = features_with(fast, false), box = features_with(fast, true);
  REQUIRE(point.frames == box.frames);
  CHECK(box.frames == 30);
  CHECK(slot_range(point, slot) > 0.05f);
  CHECK(slot_range(box, slot) < 0.5f * slot_range(point, slot));
  // A 1 Hz swing passes nearly unchanged.
  const io::Motion slow = synthetic_walker({.frames = 90, .stride_hz = 1.0});
  const float slow_point = slot_range(features_with(slow, false), slot);
  CHECK(slot_range(features_with(slow, true), slot) == doctest::Approx(slow_point).epsilon(0.1));
}
