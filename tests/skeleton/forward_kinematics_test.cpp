// Forward kinematics against hand-computed positions and an independent
// Eigen composition of the motion.h contract.
#include <doctest/doctest.h>

#include <Eigen/Geometry>
#include <numbers>
#include <random>

#include "engine/skeleton/forward_kinematics.h"
#include "skeleton/motion_builder.h"

using namespace mocapdb;
using namespace mocapdb::testing;
using skeleton::forward_kinematics;

namespace {

std::vector<double> positions_at(const io::Motion& m, uint64_t frame, std::vector<double>* rotations = nullptr) {
  std::vector<double> p(m.joints.size() * 3);
  if (rotations) rotations->assign(m.joints.size() * 9, 0);
  forward_kinematics(m, frame, p.data(), rotations ? rotations->data() : nullptr);
  return p;
}

void check_point(const std::vector<double>& p, int joint, double x, double y, double z) {
  CHECK(p[joint * 3] == doctest::Approx(x).epsilon(1e-9).scale(1));
  CHECK(p[joint * 3 + 1] == doctest::Approx(y).epsilon(1e-9).scale(1));
  CHECK(p[joint * 3 + 2] == doctest::Approx(z).epsilon(1e-9).scale(1));
}

}  // namespace

TEST_CASE("FK: root translation and a 90 degree root rotation move the child") {
  MotionBuilder b;
  b.joint("root", -1, {0, 0, 0}, {kXp, kYp, kZp, kZr, kXr, kYr});
  b.joint("child", 0, {1, 0, 0});
  b.frame({10, 20, 30, 90, 0, 0});  // Rz(90): x -> y
  b.frame({0, 0, 0, 0, 0, 90});     // Ry(90): x -> -z
  io::Motion m = b.build();
  REQUIRE(skeleton::validate_motion(m, "t").ok());
  auto p0 = positions_at(m, 0);
  check_point(p0, 0, 10, 20, 30);
  check_point(p0, 1, 10, 21, 30);
  check_point(positions_at(m, 1), 1, 0, 0, -1);
}

TEST_CASE("FK: rotation channels compose in file order (Z X Y differs from X Z Y)") {
  // R = Rz(90) * Rx(90) applied to (0,1,0): Rx takes it to (0,0,1), Rz keeps it.
  MotionBuilder zx;
  zx.joint("root", -1, {0, 0, 0}, {kZr, kXr, kYr});
  zx.joint("child", 0, {0, 1, 0});
  zx.frame({90, 90, 0});
  check_point(positions_at(zx.build(), 0), 1, 0, 0, 1);
  // R = Rx(90) * Rz(90): Rz takes (0,1,0) to (-1,0,0), Rx keeps it.
  MotionBuilder xz;
  xz.joint("root", -1, {0, 0, 0}, {kXr, kZr, kYr});
  xz.joint("child", 0, {0, 1, 0});
  xz.frame({90, 90, 0});
  check_point(positions_at(xz.build(), 0), 1, -1, 0, 0);
}

TEST_CASE("FK: a three-joint chain accumulates parent rotations") {
  MotionBuilder b;
  b.joint("root", -1, {0, 0, 0}, {kYr});
  b.joint("mid", 0, {0, 0, 1}, {kZr});
  b.joint("tip", 1, {1, 0, 0});
  b.frame({90, 90});
  // mid = Ry(90)(0,0,1) = (1,0,0); tip = mid + Ry(90) Rz(90) (1,0,0) = (1,0,0) + (0,1,0).
  auto p = positions_at(b.build(), 0);
  check_point(p, 1, 1, 0, 0);
  check_point(p, 2, 1, 1, 0);
}

TEST_CASE("FK: position channels replace only their own offset axes") {
  MotionBuilder b;
  b.joint("root", -1, {100, 100, 100}, {kXp, kYp, kZp});
  b.joint("child", 0, {5, 6, 7}, {kXp, kZr});
  b.frame({1, 2, 3, 2, 0});
  auto p = positions_at(b.build(), 0);
  check_point(p, 0, 1, 2, 3);     // the root's offset is replaced entirely
  check_point(p, 1, 3, 8, 10);    // x from the channel (2), y and z from the offset
}

TEST_CASE("FK: pre_rotation conjugates the channel rotations (ASF bone axis)") {
  // C = Rz(90): a rotation about local x becomes a rotation about world y.
  MotionBuilder b;
  b.joint("root", -1, {0, 0, 0}, {kXr});
  b.joint("child", 0, {0, 0, 1});
  b.def(0).pre_rotation = {0, -1, 0, 1, 0, 0, 0, 0, 1};
  b.frame({90});
  std::vector<double> rotations;
  auto p = positions_at(b.build(), 0, &rotations);
  check_point(p, 1, 1, 0, 0);  // Ry(90) (0,0,1) = (1,0,0)
  const double ry90[9] = {0, 0, 1, 0, 1, 0, -1, 0, 0};
  for (int i = 0; i < 9; ++i) CHECK(rotations[i] == doctest::Approx(ry90[i]).scale(1));
}

TEST_CASE("FK matches an independent Eigen composition on a random skeleton") {
  std::mt19937 rng(12345);
  std::uniform_real_distribution<double> angle(-180, 180), len(-10, 10);
  const io::Channel axes[3] = {kXr, kYr, kZr};
  MotionBuilder b;
  const int n = 12;
  for (int j = 0; j < n; ++j) {
    std::vector<io::Channel> ch;
    if (j == 0) ch = {kXp, kYp, kZp};
    for (int k = 0; k < 3; ++k) ch.push_back(axes[(j + k * (j % 2 ? 2 : 1)) % 3]);
    b.joint("j" + std::to_string(j), j == 0 ? -1 : static_cast<int>(rng() % j), {len(rng), len(rng), len(rng)}, ch);
    if (j % 3 == 1) {  // a random pre-rotation on some joints
      Eigen::Matrix3d c = (Eigen::AngleAxisd(0.7 * j, Eigen::Vector3d(1, 2, 3).normalized())).toRotationMatrix();
      for (int r = 0; r < 3; ++r)
        for (int k = 0; k < 3; ++k) b.def(j).pre_rotation[r * 3 + k] = c(r, k);
    }
  }
  io::Motion m = b.build();
  std::vector<double> row(m.channel_count);
  for (auto& v : row) v = angle(rng);
  m.values = row;
  m.frame_count = 1;
  REQUIRE(skeleton::validate_motion(m, "random").ok());
  auto p = positions_at(m, 0);

  std::vector<Eigen::Matrix3d> g(n);
  std::vector<Eigen::Vector3d> pos(n);
  for (int j = 0; j < n; ++j) {
    const io::JointDef& d = m.joints[j];
    Eigen::Matrix3d r = Eigen::Matrix3d::Identity();
    Eigen::Vector3d t(d.offset[0], d.offset[1], d.offset[2]);
    for (size_t i = 0; i < d.channels.size(); ++i) {
      const double v = row[d.channel_begin + i];
      const int code = static_cast<int>(d.channels[i]);
      if (code < 3) {
        t[code] = v;
      } else {
        r = r * Eigen::AngleAxisd(v * std::numbers::pi / 180, Eigen::Vector3d::Unit(code - 3)).toRotationMatrix();
      }
    }
    Eigen::Matrix3d c = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(d.pre_rotation.data());
    Eigen::Matrix3d local = c * r * c.transpose();
    g[j] = d.parent < 0 ? local : Eigen::Matrix3d(g[d.parent] * local);
    pos[j] = d.parent < 0 ? t : Eigen::Vector3d(pos[d.parent] + g[d.parent] * t);
  }
  for (int j = 0; j < n; ++j) {
    for (int k = 0; k < 3; ++k) CHECK(p[j * 3 + k] == doctest::Approx(pos[j][k]).epsilon(1e-9).scale(1));
  }
}

TEST_CASE("validate_motion names the problem") {
  MotionBuilder b;
  b.joint("root", -1, {0, 0, 0}, {kXr});
  b.joint("child", 0, {0, 1, 0}, {kYr});
  b.frame({1, 2});
  io::Motion good = b.build();
  CHECK(skeleton::validate_motion(good, "f.bvh").ok());

  io::Motion bad_parent = good;
  bad_parent.joints[1].parent = 1;
  Status s = skeleton::validate_motion(bad_parent, "f.bvh");
  CHECK(s.IsInvalidArgument());
  CHECK(s.message().find("f.bvh") != std::string::npos);
  CHECK(s.message().find("child") != std::string::npos);

  io::Motion bad_columns = good;
  bad_columns.joints[1].channel_begin = 5;
  CHECK(skeleton::validate_motion(bad_columns, "f").IsInvalidArgument());

  io::Motion short_values = good;
  short_values.frame_count = 1000000000000ull;
  CHECK(skeleton::validate_motion(short_values, "f").IsInvalidArgument());

  io::Motion no_time = good;
  no_time.frame_time = 0;
  CHECK(skeleton::validate_motion(no_time, "f").IsInvalidArgument());

  io::Motion nan_offset = good;
  nan_offset.joints[1].offset[1] = std::nan("");
  CHECK(skeleton::validate_motion(nan_offset, "f").IsInvalidArgument());

  io::Motion empty;
  CHECK(skeleton::validate_motion(empty, "f").IsInvalidArgument());
}
