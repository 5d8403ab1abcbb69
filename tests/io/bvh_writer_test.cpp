// BVH writer: exact round trip of BVH-sourced motions, baked ASF/AMC motions
// that keep their forward kinematics, and rejection of inconsistent input.
#include <doctest/doctest.h>

#include <limits>
#include <random>

#include "engine/io/asf_amc_reader.h"
#include "engine/io/bvh_reader.h"
#include "engine/io/bvh_writer.h"
#include "io_test_util.h"
#include "test_support.h"

namespace mocapdb::io {
namespace {

using testing::fixture;
using testing::same_bits;

// Every field of a and b is identical (values compared bit for bit).
void check_identical(const Motion& a, const Motion& b) {
  REQUIRE(a.joints.size() == b.joints.size());
  for (std::size_t j = 0; j < a.joints.size(); ++j) {
    const JointDef& x = a.joints[j];
    const JointDef& y = b.joints[j];
    CHECK(x.name == y.name);
    CHECK(x.parent == y.parent);
    CHECK(x.channels == y.channels);
    CHECK(x.channel_begin == y.channel_begin);
    CHECK(x.has_end_site == y.has_end_site);
    for (int k = 0; k < 3; ++k) {
      CHECK(same_bits(x.offset[k], y.offset[k]));
      CHECK(same_bits(x.end_site[k], y.end_site[k]));
    }
    CHECK(x.pre_rotation == y.pre_rotation);
  }
  CHECK(a.channel_count == b.channel_count);
  CHECK(a.frame_count == b.frame_count);
  CHECK(same_bits(a.frame_time, b.frame_time));
  REQUIRE(a.values.size() == b.values.size());
  std::size_t differing = 0;
  for (std::size_t i = 0; i < a.values.size(); ++i) differing += same_bits(a.values[i], b.values[i]) ? 0 : 1;
  CHECK(differing == 0);
}

Motion round_trip(const Motion& m) {
  Result<std::string> text = write_bvh(m);
  REQUIRE_MESSAGE(text.ok(), text.status().ToString());
  // The text's precision is under test, not the reader's bounds (the
  // random values reach 1.8e308, far past ReaderLimits::max_abs_value).
  ReaderLimits unbounded;
  unbounded.max_abs_value = std::numeric_limits<double>::infinity();
  Result<Motion> back = parse_bvh(*text, "written.bvh", unbounded);
  REQUIRE_MESSAGE(back.ok(), back.status().ToString());
  return std::move(back).value();
}

TEST_CASE("bvh writer: the tiny fixture round-trips exactly") {
  Result<Motion> m = read_bvh_file(fixture("bad/tiny_two_joints.bvh"));
  REQUIRE(m.ok());
  check_identical(*m, round_trip(*m));
  CHECK(write_bvh(*m)->find("Frame Time: 0.0333333\n1 2 3 10 20 30 -1 -2 -3\n") != std::string::npos);
}

TEST_CASE("bvh writer: random values with awkward bit patterns round-trip exactly") {
  Result<Motion> base = read_bvh_file(fixture("bad/tiny_two_joints.bvh"));
  REQUIRE(base.ok());
  Motion m = *base;
  const unsigned seed = 12345;
  CAPTURE(seed);
  std::mt19937_64 rng(seed);
  m.frame_count = 500;
  m.values.resize(m.frame_count * m.channel_count);
  for (double& v : m.values) {
    std::uint64_t bits = rng();
    std::memcpy(&v, &bits, sizeof v);
    if (!std::isfinite(v)) v = std::ldexp(static_cast<double>(bits % 1000003), -static_cast<int>(bits % 1070));
  }
  m.values[0] = 5e-324;  // smallest subnormal
  m.values[1] = -0.0;
  m.values[2] = 1.7976931348623157e308;
  m.frame_time = 1.0 / 120;
  m.joints[1].offset = {0.1, 1.0 / 3, -2e-300};
  check_identical(m, round_trip(m));
}

TEST_CASE("bvh writer: ASF/AMC motions are baked with the same joint positions") {
  Result<Motion> m = read_asf_amc_files(fixture("bad/tiny.asf"), fixture("bad/tiny.amc"));
  REQUIRE(m.ok());
  Motion back = round_trip(*m);
  REQUIRE(back.joints.size() == m->joints.size());
  // knee (pre_rotation Rz(30), one dof) becomes Z Y X; the rest stay as they were.
  CHECK(back.joints[2].channels == std::vector<Channel>{Channel::kZrotation, Channel::kYrotation, Channel::kXrotation});
  CHECK(back.joints[0].channels == m->joints[0].channels);
  CHECK(back.joints[3].channels.empty());
  CHECK(back.channel_count == m->channel_count + 2);
  for (std::uint64_t f = 0; f < m->frame_count; ++f) {
    std::vector<double> a = testing::world_positions(*m, f);
    std::vector<double> b = testing::world_positions(back, f);
    for (std::size_t i = 0; i < a.size(); ++i) CHECK(b[i] == doctest::Approx(a[i]).epsilon(1e-12));
  }
}

TEST_CASE("bvh writer: rejects motions BVH cannot express faithfully") {
  Result<Motion> base = read_bvh_file(fixture("bad/tiny_two_joints.bvh"));
  REQUIRE(base.ok());
  Motion m = *base;
  m.joints[1].parent = -1;
  CHECK(write_bvh(m).status().code() == Status::Code::kNotSupported);
  // Names of several words are written as they are (parse_bvh reads them
  // back); what it would read otherwise is refused.
  m = *base;
  m.joints[1].name = "Left Knee";
  REQUIRE(write_bvh(m).ok());
  CHECK(parse_bvh(*write_bvh(m), "again.bvh")->joints[1].name == "Left Knee");
  for (const char* fine : {"ROOT", "OFFSET Knee", "Tail End"}) {  // a keyword first is a name (fuzz finding)
    m = *base;
    m.joints[1].name = fine;
    REQUIRE_MESSAGE(write_bvh(m).ok(), fine);
    CHECK(parse_bvh(*write_bvh(m), "again.bvh")->joints[1].name == fine);
  }
  for (const char* bad : {"Left  Knee", " Knee", "Knee ", "Left\tKnee", "Left\nKnee", "Left { Knee", "} Knee", "Left } Knee", "Left OFFSET", "", "{"}) {
    m = *base;
    m.joints[1].name = bad;
    CHECK_MESSAGE(write_bvh(m).status().IsInvalidArgument(), bad);
  }
  m = *base;
  m.values.pop_back();
  CHECK(write_bvh(m).status().IsInvalidArgument());
  m = *base;
  m.values[4] = std::nan("");
  CHECK(write_bvh(m).status().message() == "write_bvh: non-finite channel value");
  m = *base;
  m.joints[1].channel_begin = 5;
  CHECK(write_bvh(m).status().message() == "write_bvh: overlapping channel columns");
  m = *base;
  m.frame_time = 0;
  CHECK(write_bvh(m).status().IsInvalidArgument());
  m = *base;
  m.joints.clear();
  CHECK(write_bvh(m).status().IsInvalidArgument());
}

}  // namespace
}  // namespace mocapdb::io
