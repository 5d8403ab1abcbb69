// Relational pose features on hand-built raw feature rows: each value's
// meaning, the mirror symmetry (pairs swap, nothing else changes), and the
// velocity half of the row; on real data, raised hands and value ranges.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "engine/features/features.h"
#include "engine/features/relational.h"
#include "engine/io/motion_reader.h"
#include "engine/skeleton/canonical.h"
#include "engine/skeleton/skeleton.h"
#include "test_support.h"

using namespace mocapdb;
using features::kFeatureDim;
using features::kRelationalDim;
using J = skeleton::CanonicalJoint;

namespace {

struct V {
  float x, y, z;
};

void set(std::vector<float>& row, int offset, J j, V v) {
  float* p = row.data() + offset + skeleton::index_of(j) * 3;
  p[0] = v.x, p[1] = v.y, p[2] = v.z;
}

// A standing pose (heights, root at the origin), left arm raised straight
// above the head, right elbow bent 90 degrees with the hand in front.
std::vector<float> pose_row() {
  std::vector<float> row(kFeatureDim, 0.f);
  const int P = features::kPositionOffset, A = features::kAngleOffset;
  set(row, P, J::kChest, {0, 0.15f, 0});
  set(row, P, J::kNeck, {0, 0.3f, 0});
  set(row, P, J::kHead, {0, 0.4f, 0});
  set(row, P, J::kLeftShoulder, {0.1f, 0.28f, 0});
  set(row, P, J::kLeftElbow, {0.1f, 0.45f, 0});
  set(row, P, J::kLeftWrist, {0.1f, 0.6f, 0});
  set(row, P, J::kRightShoulder, {-0.1f, 0.28f, 0});
  set(row, P, J::kRightElbow, {-0.1f, 0.12f, 0});
  set(row, P, J::kRightWrist, {-0.1f, 0.12f, 0.15f});
  set(row, P, J::kLeftHip, {0.06f, -0.02f, 0});
  set(row, P, J::kLeftKnee, {0.06f, -0.27f, 0});
  set(row, P, J::kLeftAnkle, {0.06f, -0.5f, 0});
  set(row, P, J::kRightHip, {-0.06f, -0.02f, 0});
  set(row, P, J::kRightKnee, {-0.06f, -0.27f, 0.02f});
  set(row, P, J::kRightAnkle, {-0.06f, -0.4f, -0.1f});
  set(row, A, J::kLeftElbow, {0, 1, 0});
  set(row, A, J::kLeftWrist, {0, 1, 0});
  set(row, A, J::kRightElbow, {0, -1, 0});
  set(row, A, J::kRightWrist, {0, 0, 1});
  set(row, A, J::kLeftKnee, {0, -1, 0});
  set(row, A, J::kLeftAnkle, {0, -1, 0});
  set(row, A, J::kRightKnee, {0, -0.995f, 0.0998f});
  set(row, A, J::kRightAnkle, {0, -0.6f, -0.8f});
  return row;
}

std::vector<float> mirrored(const std::vector<float>& row) {
  std::vector<float> out(kFeatureDim, 0.f);
  for (int g = 0; g < 3; ++g) {
    for (int j = 1; j < skeleton::kCanonicalJointCount; ++j) {
      const int m = skeleton::index_of(skeleton::mirror_joint(skeleton::joint_at(j)));
      for (int c = 0; c < 3; ++c)
        out[g * features::kGroupDim + j * 3 + c] = (c == 0 ? -1.f : 1.f) * row[g * features::kGroupDim + m * 3 + c];
    }
  }
  return out;
}

std::vector<float> values(const std::vector<float>& row) {
  std::vector<float> v(kRelationalDim);
  features::relational_values(row.data(), v.data());
  return v;
}

}  // namespace

TEST_CASE("relational values mean what relational.h says") {
  const auto v = values(pose_row());
  CHECK(v[0] == doctest::Approx(std::sqrt(0.04 + 0.48 * 0.48 + 0.0225)).epsilon(1e-5));  // hands apart
  CHECK(v[1] == doctest::Approx(std::sqrt(0.01 + 0.04)).epsilon(1e-5));                  // left hand to head
  CHECK(v[7] == doctest::Approx(std::sqrt(0.0144 + 0.01 + 0.01)).epsilon(1e-5));          // feet apart
  CHECK(v[10] == doctest::Approx(0.2));    // left hand above the head
  CHECK(v[11] == doctest::Approx(-0.28));  // right hand below it
  CHECK(v[12] > 0);
  CHECK(v[13] < 0);
  CHECK(v[16] == doctest::Approx(0.0));  // the left foot is the lower one
  CHECK(v[17] == doctest::Approx(0.1));  // the right one is lifted
  CHECK(v[18] == doctest::Approx(0.0));
  CHECK(v[19] == doctest::Approx(0.15));  // right hand in front of the chest
  CHECK(v[20] == doctest::Approx(0.1));   // outward offsets, both positive
  CHECK(v[21] == doctest::Approx(0.1));
  CHECK(v[22] == doctest::Approx(1.0));  // left elbow straight
  CHECK(v[23] == doctest::Approx(0.0));  // right elbow at 90 degrees
  CHECK(v[24] == doctest::Approx(1.0));
  CHECK(v[25] == doctest::Approx(-0.995 * -0.6 + 0.0998 * -0.8).epsilon(1e-4));
}

TEST_CASE("mirroring swaps the left and right entries and keeps the rest") {
  const auto a = values(pose_row()), b = values(mirrored(pose_row()));
  // Pairs (left, right) per relational.h; the rest are their own mirror.
  const int pairs[][2] = {{1, 2}, {3, 4}, {5, 6}, {8, 9}, {10, 11}, {12, 13}, {14, 15},
                          {16, 17}, {18, 19}, {20, 21}, {22, 23}, {24, 25}};
  std::vector<int> partner(kRelationalDim);
  for (int i = 0; i < kRelationalDim; ++i) partner[i] = i;
  for (const auto& p : pairs) partner[p[0]] = p[1], partner[p[1]] = p[0];
  for (int i = 0; i < kRelationalDim; ++i) CHECK_MESSAGE(b[i] == doctest::Approx(a[partner[i]]), "value " << i);
  CHECK(a[0] == doctest::Approx(b[0]));
  CHECK(a[7] == doctest::Approx(b[7]));
  CHECK(a[10] != doctest::Approx(a[11]));  // the pose is not symmetric: the check can fail
}

TEST_CASE("the relational row ends with the values' time derivatives") {
  // The left hand rises 0.05 heights per frame: at 10 fps its height over
  // the head grows 0.5 heights/s; the end frames use one-sided differences.
  const std::uint32_t frames = 4;
  std::vector<float> rows;
  for (std::uint32_t t = 0; t < frames; ++t) {
    auto row = pose_row();
    row[features::kPositionOffset + skeleton::index_of(J::kLeftWrist) * 3 + 1] += 0.05f * static_cast<float>(t);
    rows.insert(rows.end(), row.begin(), row.end());
  }
  std::vector<float> out(frames * features::kRelationalRowDim);
  features::relational_rows(rows.data(), frames, 10.0, out.data());
  for (std::uint32_t t = 0; t < frames; ++t) {
    const float* r = out.data() + t * features::kRelationalRowDim;
    CHECK(r[10] == doctest::Approx(0.2 + 0.05 * t));
    CHECK(r[kRelationalDim + 10] == doctest::Approx(0.5).epsilon(1e-4));
    CHECK(r[kRelationalDim + 11] == doctest::Approx(0.0));
  }
  std::vector<float> single(features::kRelationalRowDim, 1.f);
  features::relational_rows(rows.data(), 1, 10.0, single.data());
  for (int i = 0; i < kRelationalDim; ++i) CHECK(single[kRelationalDim + i] == 0.f);
}

TEST_CASE("real data: raised hands are above the head, every value finite and in range") {
  namespace fs = std::filesystem;
  const fs::path dir = testing::require_data_dir() / "bandai" / "dataset-2";
  int checked = 0;
  for (const char* hand : {"left", "right"}) {
    for (int id = 1; id <= 3; ++id) {
      char name[96];
      std::snprintf(name, sizeof name, "dataset-2_raise-up-%s-hand_active_%03d.bvh", hand, id);
      auto motion = io::read_motion_file(dir / name);
      REQUIRE_MESSAGE(motion.ok(), motion.status().ToString());
      auto map = skeleton::map_to_canonical(*motion, name);
      REQUIRE(map.ok());
      auto f = features::compute_features(*motion, *map, {});
      REQUIRE(f.ok());
      std::vector<float> rel(std::size_t{f->frames} * features::kRelationalRowDim);
      features::relational_rows(f->values.data(), f->frames, 10.0, rel.data());
      float raised = -1, other = -1;  // highest wrist-over-head of the raised / the other hand
      const bool left = std::string(hand) == "left";
      for (std::uint32_t t = 0; t < f->frames; ++t) {
        const float* r = rel.data() + std::size_t{t} * features::kRelationalRowDim;
        for (int i = 0; i < features::kRelationalRowDim; ++i) REQUIRE(std::isfinite(r[i]));
        for (int i = 0; i < 10; ++i) CHECK((r[i] >= 0 && r[i] < 2));
        for (int i = 22; i < 26; ++i) CHECK((r[i] >= -1.001f && r[i] <= 1.001f));
        raised = std::max(raised, r[left ? 10 : 11]);
        other = std::max(other, r[left ? 11 : 10]);
      }
      CHECK_MESSAGE(raised > 0, name);
      CHECK_MESSAGE(other < 0, name);
      ++checked;
    }
  }
  CHECK(checked == 6);
}
