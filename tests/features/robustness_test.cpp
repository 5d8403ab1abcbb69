// Hostile inputs: randomly damaged motions and options must give either
// finite features or a clear error — never a crash, NaN or a huge allocation.
// The seed of each case is printed on failure.
#include <doctest/doctest.h>

#include <cmath>
#include <limits>
#include <random>

#include "engine/features/features.h"
#include "engine/skeleton/skeleton.h"
#include "skeleton/motion_builder.h"

using namespace mocapdb;

namespace {

double hostile_value(std::mt19937& rng) {
  static const double kSpecial[] = {0.0, -0.0, 1e300, -1e300, 1e-300, 360.0, -720.0, 1e9,
                                    std::numeric_limits<double>::quiet_NaN(),
                                    std::numeric_limits<double>::infinity(), 4.9e-324};
  std::uniform_int_distribution<size_t> pick(0, std::size(kSpecial) - 1);
  return kSpecial[pick(rng)];
}

void damage(io::Motion* m, std::mt19937& rng) {
  std::uniform_int_distribution<int> what(0, 9);
  std::uniform_int_distribution<size_t> joint(0, m->joints.size() - 1);
  std::uniform_int_distribution<size_t> value(0, m->values.empty() ? 0 : m->values.size() - 1);
  const int changes = 1 + static_cast<int>(rng() % 4);
  for (int c = 0; c < changes; ++c) {
    switch (what(rng)) {
      case 0: if (!m->values.empty()) m->values[value(rng)] = hostile_value(rng); break;
      case 1: m->joints[joint(rng)].offset[rng() % 3] = hostile_value(rng); break;
      case 2: m->joints[joint(rng)].parent = static_cast<int32_t>(rng() % 40) - 2; break;
      case 3: m->joints[joint(rng)].channel_begin = static_cast<uint32_t>(rng()); break;
      case 4: m->frame_time = hostile_value(rng); break;
      case 5: m->frame_count = rng() % 2 ? 0 : (1ull << 40); break;
      case 6: for (auto& j : m->joints) j.offset = {0, 0, 0}; break;
      case 7: m->joints[joint(rng)].pre_rotation[rng() % 9] = hostile_value(rng); break;
      case 8: m->values.resize(m->values.size() / 2); break;
      default: for (auto& v : m->values) v *= 1e200; break;
    }
  }
}

}  // namespace

TEST_CASE("randomly damaged motions give finite features or an error") {
  const io::Motion clean = testing::synthetic_walker({.frames = 25, .yaw_rate = 10});
  auto clean_map = skeleton::map_to_canonical(clean, "walker");
  REQUIRE(clean_map.ok());
  int accepted = 0, rejected = 0;
  for (uint32_t seed = 1; seed <= 400; ++seed) {
    CAPTURE(seed);
    std::mt19937 rng(seed);
    io::Motion m = clean;
    damage(&m, rng);
    features::FeatureOptions options;
    options.fps = seed % 7 == 0 ? hostile_value(rng) : 5.0 + seed % 50;
    auto mapped = skeleton::map_to_canonical(m, "damaged");
    const skeleton::JointMapping& map = mapped.ok() ? *mapped : *clean_map;
    auto f = features::compute_features(m, map, options);
    if (!f.ok()) {
      CHECK(f.status().IsInvalidArgument());
      CHECK_FALSE(f.status().message().empty());
      ++rejected;
      continue;
    }
    ++accepted;
    REQUIRE(f->values.size() == size_t{f->frames} * features::kFeatureDim);
    for (float v : f->values) REQUIRE(std::isfinite(v));
    CHECK(std::isfinite(f->height_m));
  }
  CHECK(accepted > 20);
  CHECK(rejected > 20);
}

TEST_CASE("bad weights and per_dimension_scale are clear errors") {
  const io::Motion m = testing::synthetic_walker({.frames = 12, .yaw_rate = 0});
  auto map = skeleton::map_to_canonical(m, "walker");
  REQUIRE(map.ok());
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (float bad : {-0.5f, 1.5f, nan}) {
    features::FeatureOptions options;
    options.per_dimension_scale = bad;
    auto f = features::compute_features(m, *map, options);
    REQUIRE_FALSE(f.ok());
    CHECK(f.status().message().find("per_dimension_scale") != std::string::npos);
  }
  features::FeatureOptions negative;
  negative.velocity_weight = -1;
  CHECK(features::compute_features(m, *map, negative).status().IsInvalidArgument());
  features::FeatureOptions bad_joint;
  bad_joint.joint_weights[5] = nan;
  auto f = features::compute_features(m, *map, bad_joint);
  REQUIRE_FALSE(f.ok());
  CHECK(f.status().message().find("joint weights") != std::string::npos);
  bad_joint.joint_weights[5] = -1;
  CHECK(features::compute_features(m, *map, bad_joint).status().IsInvalidArgument());
  features::FeatureOptions fine;
  fine.per_dimension_scale = 1;
  CHECK(features::compute_features(m, *map, fine).ok());
}
