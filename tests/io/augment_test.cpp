// Motion augmentation: deterministic, within its stated ranges, skeleton and
// root path untouched, and bad options rejected.
#include <doctest/doctest.h>

#include <cmath>

#include "engine/io/augment.h"
#include "engine/io/bvh_reader.h"
#include "test_support.h"

namespace mocapdb::io {
namespace {

Motion cmu_clip() {
  auto m = read_bvh_file(testing::fixture("cmu/bvh/131_01.bvh"));
  REQUIRE_MESSAGE(m.ok(), m.status().ToString());
  return std::move(m).value();
}

TEST_CASE("augment_motion: same seed same take, other seed other take, ranges kept") {
  const Motion src = cmu_clip();
  AugmentOptions o;
  auto a = augment_motion(src, o, 11);
  auto b = augment_motion(src, o, 11);
  auto c = augment_motion(src, o, 12);
  REQUIRE(a.ok());
  REQUIRE(b.ok());
  REQUIRE(c.ok());
  CHECK(a->values == b->values);
  CHECK(a->frame_time == b->frame_time);
  CHECK(a->values != c->values);
  for (const Motion* m : {&*a, &*c}) {
    CHECK(m->joints.size() == src.joints.size());
    CHECK(m->channel_count == src.channel_count);
    CHECK(m->values.size() == m->frame_count * m->channel_count);
    CHECK(m->frame_count >= static_cast<std::uint64_t>(std::floor(o.min_keep * src.frame_count)));
    CHECK(m->frame_count <= src.frame_count);
    CHECK(m->frame_time >= src.frame_time / o.max_tempo * (1 - 1e-12));
    CHECK(m->frame_time <= src.frame_time * o.max_tempo * (1 + 1e-12));
  }
}

TEST_CASE("augment_motion: root translation kept, rotations moved by a bounded amount") {
  const Motion src = cmu_clip();
  AugmentOptions o;
  o.min_keep = 1;  // no crop: frames line up
  auto a = augment_motion(src, o, 3);
  REQUIRE(a.ok());
  REQUIRE(a->frame_count == src.frame_count);
  double max_rotation_change = 0, max_translation_change = 0;
  for (const JointDef& j : src.joints)
    for (std::size_t c = 0; c < j.channels.size(); ++c) {
      const bool rotation = j.channels[c] >= Channel::kXrotation;
      for (std::uint64_t f = 0; f < src.frame_count; ++f) {
        const std::size_t at = f * src.channel_count + j.channel_begin + c;
        const double change = std::abs(a->values[at] - src.values[at]);
        (rotation ? max_rotation_change : max_translation_change) =
            std::max(rotation ? max_rotation_change : max_translation_change, change);
      }
    }
  CHECK(max_translation_change == 0);
  CHECK(max_rotation_change > 0.1);
  CHECK(max_rotation_change < 8 * (o.posture_deg + o.tremor_deg));  // 8 sigma
}

TEST_CASE("augment_motion rejects bad options and empty motions") {
  const Motion src = cmu_clip();
  AugmentOptions o;
  o.min_keep = 0;
  CHECK(augment_motion(src, o, 1).status().IsInvalidArgument());
  o = {};
  o.max_tempo = 0.5;
  CHECK(augment_motion(src, o, 1).status().IsInvalidArgument());
  o = {};
  o.tremor_period = 0;
  CHECK(augment_motion(src, o, 1).status().IsInvalidArgument());
  CHECK(augment_motion(Motion{}, AugmentOptions{}, 1).status().IsInvalidArgument());
}

}  // namespace
}  // namespace mocapdb::io
