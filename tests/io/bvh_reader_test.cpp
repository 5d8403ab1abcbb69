// BVH reader: known values from hand-written fixtures, every bad-input case
// with its exact message (file, line, problem), limits, and number syntax.
#include <doctest/doctest.h>

#include <limits>

#include "engine/io/bvh_reader.h"
#include "engine/io/bvh_writer.h"
#include "engine/io/text_cursor.h"
#include "io_test_util.h"
#include "test_support.h"

namespace mocapdb::io {
namespace {

using testing::fixture;
using testing::same_bits;

const char* kHierarchy =
    "HIERARCHY\nROOT A\n{\n OFFSET 0 0 0\n CHANNELS 3 Xrotation Yrotation Zrotation\n}\n";

std::string error_of(std::string_view text, const ReaderLimits& limits = {}) {
  Result<Motion> r = parse_bvh(text, "mem.bvh", limits);
  REQUIRE_FALSE(r.ok());
  CHECK(r.status().IsInvalidArgument());
  return r.status().message();
}

void check_tiny(const Motion& m) {
  REQUIRE(m.joints.size() == 2);
  CHECK(m.format == SourceFormat::kBvh);
  CHECK(m.joints[0].name == "Hips");
  CHECK(m.joints[0].parent == -1);
  CHECK(m.joints[0].channels ==
        std::vector<Channel>{Channel::kXposition, Channel::kYposition, Channel::kZposition, Channel::kZrotation,
                             Channel::kXrotation, Channel::kYrotation});
  CHECK(m.joints[0].channel_begin == 0);
  CHECK_FALSE(m.joints[0].has_end_site);
  CHECK(m.joints[1].name == "Knee");
  CHECK(m.joints[1].parent == 0);
  CHECK(m.joints[1].offset == std::array<double, 3>{1.5, -10, 0.25});
  CHECK(m.joints[1].channels == std::vector<Channel>{Channel::kZrotation, Channel::kYrotation, Channel::kXrotation});
  CHECK(m.joints[1].channel_begin == 6);
  CHECK(m.joints[1].has_end_site);
  CHECK(m.joints[1].end_site == std::array<double, 3>{0, -12.5, 1e-3});
  CHECK(m.joints[1].pre_rotation == std::array<double, 9>{1, 0, 0, 0, 1, 0, 0, 0, 1});
  CHECK(m.channel_count == 9);
  CHECK(m.frame_count == 3);
  CHECK(m.frame_time == 0.0333333);
  CHECK(m.fps() == doctest::Approx(30.0).epsilon(1e-5));
  CHECK(m.metres_per_unit == 0);
  const std::vector<double> expected = {1,   2,   3,   10, 20,   30,  -1, -2, -3,  1.5, 2.5, 3.5, 11, 21,
                                        31,  -1.5, -2.5, -3.5, 0, -0.0, 1e-05, 360, -180, 0.1, 7, 8, 9};
  REQUIRE(m.values.size() == expected.size());
  for (std::size_t i = 0; i < expected.size(); ++i) CHECK(same_bits(m.values[i], expected[i]));
}

TEST_CASE("bvh: tiny two-joint file gives the known hierarchy and values") {
  Result<Motion> r = read_bvh_file(fixture("bad/tiny_two_joints.bvh"));
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  check_tiny(*r);
}

TEST_CASE("bvh: CRLF, tabs, exponents, '+' and blank lines read the same values") {
  Result<Motion> r = read_bvh_file(fixture("bad/tiny_crlf_tabs.bvh"));
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  check_tiny(*r);
}

TEST_CASE("bvh: every bad fixture names its file, line and problem") {
  struct Case {
    const char* file;
    const char* where_and_problem;
  };
  const Case cases[] = {
      {"empty.bvh", ":1: empty file (expected HIERARCHY)"},
      {"binary_garbage.bvh", ":1: expected HIERARCHY at the start of a BVH file, got '\\x91\\xb5\\x92\\xf0\\xed='"},
      {"truncated_hierarchy.bvh", ":10: unexpected end of file inside joint 'Knee' (missing '}')"},
      {"missing_motion.bvh", ":16: missing MOTION section (the file ends after the hierarchy)"},
      {"missing_frames.bvh", ":17: expected 'Frames:' after MOTION, got 'Frame'"},
      {"missing_frame_time.bvh", ":18: expected 'Frame' (Frame Time) after Frames, got '1'"},
      {"bad_frame_time.bvh", ":18: Frame Time must be a positive number, got '0'"},
      {"truncated_frames.bvh", ":20: file ends after 1 of the 2 declared frames (truncated?)"},
      {"truncated_mid_row.bvh", ":20: frame 2 has 4 values, expected 9"},
      {"too_few_values.bvh", ":20: frame 2 has 8 values, expected 9"},
      {"too_many_values.bvh", ":19: frame 1 has more than 9 values"},
      {"extra_rows.bvh", ":21: data after the 2 declared frames: '1'"},
      {"not_a_number.bvh", ":20: not a number: 'abc' in frame 2"},
      {"nan_value.bvh", ":20: non-finite value 'nan' in frame 2"},
      {"inf_value.bvh", ":19: non-finite value 'inf' in frame 1"},
      {"negative_frames.bvh", ":17: negative frame count '-5'"},
      {"absurd_frames.bvh", ":17: frame count 1000000000000 exceeds the limit of 10000000"},
      {"unknown_channel.bvh", ":9: unknown channel name 'Wrotation'"},
      {"channel_count_mismatch.bvh", ":9: CHANNELS 3 lists only 2 channel names"},
      {"unbalanced_braces.bvh", ":15: unbalanced braces: MOTION inside joint 'Hips'"},
      {"extra_close_brace.bvh", ":16: expected MOTION after the hierarchy, got '}'"},
  };
  for (const Case& c : cases) {
    CAPTURE(c.file);
    std::filesystem::path path = fixture(std::string("bad/") + c.file);
    REQUIRE(std::filesystem::exists(path));
    Result<Motion> r = read_bvh_file(path);
    REQUIRE_FALSE(r.ok());
    CHECK(r.status().IsInvalidArgument());
    CHECK(r.status().message() == path.string() + c.where_and_problem);
  }
}

TEST_CASE("bvh: a header claiming 10^12 frames does not allocate for them") {
  // With the frame limit lifted the reader must still only reserve what the
  // remaining text can hold (ASan/UBSan builds would abort on a 8 TB request).
  ReaderLimits unlimited;
  unlimited.max_frames = std::numeric_limits<std::uint64_t>::max();
  unlimited.max_values = std::numeric_limits<std::uint64_t>::max();
  std::string text = std::string(kHierarchy) + "MOTION\nFrames: 1000000000000\nFrame Time: 0.01\n1 2 3\n";
  CHECK(error_of(text, unlimited) == "mem.bvh:11: file ends after 1 of the 1000000000000 declared frames (truncated?)");
  CHECK(error_of(std::string(kHierarchy) + "MOTION\nFrames: 99999999999999999999999\nFrame Time: 0.01\n1 2 3\n") ==
        "mem.bvh:8: absurd frame count '99999999999999999999999'");
}

TEST_CASE("bvh: frame count and value limits") {
  ReaderLimits limits;
  limits.max_values = 5;
  CHECK(error_of(std::string(kHierarchy) + "MOTION\nFrames: 2\nFrame Time: 0.01\n1 2 3\n4 5 6\n", limits) ==
        "mem.bvh:8: 2 frames x 3 channels exceeds the limit of 5 values");
  CHECK(error_of(std::string(kHierarchy) + "MOTION\nFrames: 0\nFrame Time: 0.01\n") ==
        "mem.bvh:8: Frames: 0 (a clip needs at least one frame)");
  CHECK(error_of(std::string(kHierarchy) + "MOTION\nFrames: 1.5\nFrame Time: 0.01\n1 2 3\n") ==
        "mem.bvh:8: frame count is not a whole number: '1.5'");
  CHECK(error_of(std::string(kHierarchy) + "MOTION\nFrames: 1\nFrame Time: nan\n1 2 3\n") ==
        "mem.bvh:9: Frame Time must be a positive number, got 'nan'");
  // A rate of 1e300 fps (or a frame a century) is a typo or hostile, not a clip.
  CHECK(error_of(std::string(kHierarchy) + "MOTION\nFrames: 1\nFrame Time: 1e-300\n1 2 3\n") ==
        "mem.bvh:9: Frame Time 1e-300 is outside 0.0001..60 seconds");
  CHECK(error_of(std::string(kHierarchy) + "MOTION\nFrames: 1\nFrame Time: 1e300\n1 2 3\n") ==
        "mem.bvh:9: Frame Time 1e300 is outside 0.0001..60 seconds");
  CHECK(parse_bvh(std::string(kHierarchy) + "MOTION\nFrames: 1\nFrame Time: 0.0001\n1 2 3\n", "mem.bvh", {}).ok());
}

std::string chain(int joints) {
  std::string s = "HIERARCHY\nROOT J0\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n";
  for (int i = 1; i < joints; ++i) s += "JOINT J" + std::to_string(i) + "\n{\nOFFSET 0 1 0\nCHANNELS 1 Xrotation\n";
  for (int i = 0; i < joints; ++i) s += "}\n";
  s += "MOTION\nFrames: 1\nFrame Time: 0.01\n";
  for (int i = 0; i < joints; ++i) s += "0 ";
  return s + "\n";
}

TEST_CASE("bvh: joint count and depth limits") {
  REQUIRE(parse_bvh(chain(100), "chain.bvh").ok());
  ReaderLimits limits;
  limits.max_depth = 50;
  CHECK(error_of(chain(100), limits) == "mem.bvh:202: hierarchy deeper than the limit of 50");
  limits = {};
  limits.max_joints = 10;
  CHECK(error_of(chain(100), limits) == "mem.bvh:42: more joints than the limit of 10");
  // The default depth limit stops a hostile 100 000-deep file before the stack.
  CHECK(error_of(chain(100000)).find("hierarchy deeper than the limit of 128") != std::string::npos);
  // With the limits lifted, 100 000 levels parse: the reader does not recurse.
  limits = {};
  limits.max_depth = std::numeric_limits<std::uint32_t>::max();
  limits.max_joints = std::numeric_limits<std::uint32_t>::max();
  Result<Motion> deep = parse_bvh(chain(100000), "deep.bvh", limits);
  REQUIRE_MESSAGE(deep.ok(), deep.status().ToString());
  CHECK(deep->joints.back().parent == 99998);
  Result<std::string> written = write_bvh(*deep);  // the writer does not recurse either
  REQUIRE(written.ok());
  CHECK(parse_bvh(*written, "deep2.bvh", limits)->joints.size() == 100000);
}

TEST_CASE("bvh: structural errors") {
  auto hier = [](std::string joint_body) {
    return "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\n" + joint_body + "}\nMOTION\nFrames: 1\nFrame Time: 0.01\n1\n";
  };
  CHECK(error_of(hier("CHANNELS 2 Xrotation xrotation\n")) == "mem.bvh:5: channel 'xrotation' listed twice for joint 'A'");
  CHECK(error_of(hier("CHANNELS 7 Xrotation\n")) == "mem.bvh:5: CHANNELS count must be a whole number from 0 to 6, got '7'");
  CHECK(error_of(hier("CHANNELS 1 Xrotation Yrotation\n")) == "mem.bvh:5: unexpected 'Yrotation' in joint 'A'");
  CHECK(error_of(hier("CHANNELS 1 Xrotation\nOFFSET 1 2 3\n")) == "mem.bvh:6: second OFFSET in joint 'A'");
  CHECK(error_of(hier("CHANNELS 1 Xrotation\nFOO\n")) == "mem.bvh:6: unexpected 'FOO' in joint 'A'");
  CHECK(error_of(hier("CHANNELS 1 Xrotation\nEnd Site\n{\nOFFSET 1 2\n}\n")) == "mem.bvh:9: not a number: '}' in OFFSET");
  CHECK(error_of(hier("CHANNELS 1 Xrotation\nEnd Site\n{\nOFFSET 1 2 x\n}\n")) == "mem.bvh:8: not a number: 'x' in OFFSET");
  CHECK(error_of(hier("CHANNELS 1 Xrotation\nEnd Site\n{ OFFSET 0 0 0 }\nEnd Site\n{ OFFSET 0 0 0 }\n")) ==
        "mem.bvh:8: second End Site in joint 'A'");
  CHECK(error_of(hier("CHANNELS 0\n")) == "mem.bvh:9: the hierarchy declares no channels");
  CHECK(error_of(hier("CHANNELS 1 Xrotation\nJOINT {\n")) == "mem.bvh:6: joint without a name");
  std::string two_roots = "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n}\nROOT B\n{\n}\n";
  CHECK(error_of(two_roots) == "mem.bvh:7: a second ROOT: files with several skeletons are not supported");
  CHECK(error_of("HIERARCHY\n") == "mem.bvh:2: unexpected end of file: expected 'ROOT' after HIERARCHY");
  CHECK(error_of("   \n\n") == "mem.bvh:3: empty file (expected HIERARCHY)");
}

TEST_CASE("bvh: a joint name may repeat (the mapping decides whether that matters)") {
  std::string text =
      "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 1 Yrotation\nJOINT Leg\n{\nOFFSET 0 1 0\nCHANNELS 0\n"
      "JOINT Foot\n{\nOFFSET 0 1 0\nCHANNELS 0\n}\n}\nJOINT Leg\n{\nOFFSET 0 1 0\nCHANNELS 0\n}\n}\n"
      "MOTION\nFrames: 1\nFrame Time: 0.5\n4\n";
  Result<Motion> r = parse_bvh(text, "mem.bvh");
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  REQUIRE(r->joints.size() == 4);
  CHECK(r->joints[1].name == "Leg");
  CHECK(r->joints[3].name == "Leg");
}

TEST_CASE("bvh: a file whose lines end in CR alone (classic Mac OS) reads as an LF file, errors on the right line") {
  std::string lf = std::string(kHierarchy) + "MOTION\nFrames: 2\nFrame Time: 0.5\n1 2 3\n4 5 6\n";
  std::string cr = lf;
  for (char& c : cr)
    if (c == '\n') c = '\r';
  Result<Motion> a = parse_bvh(lf, "lf.bvh");
  Result<Motion> b = parse_bvh(cr, "cr.bvh");
  REQUIRE(a.ok());
  REQUIRE_MESSAGE(b.ok(), b.status().ToString());
  CHECK(b->values == a->values);
  CHECK(b->frame_time == a->frame_time);
  // A file with LFs keeps its CRs as blanks: doubled CRs before an LF, a
  // stray CR inside a row.
  std::string doubled = lf;
  doubled.replace(doubled.find("MOTION\n"), 7, "MOTION\r\r\n");
  doubled.replace(doubled.find("4 5 6"), 5, "4\r5 6");
  Result<Motion> d = parse_bvh(doubled, "doubled.bvh");
  REQUIRE_MESSAGE(d.ok(), d.status().ToString());
  CHECK(d->values == a->values);
  std::string doubled_bad = doubled;
  doubled_bad.replace(doubled_bad.find("1 2 3"), 5, "1 y 3");
  CHECK(error_of(doubled_bad) == "mem.bvh:10: not a number: 'y' in frame 1");
  std::string bad = cr;
  bad.replace(bad.find("4 5 6"), 5, "4 x 6");
  CHECK(error_of(bad) == "mem.bvh:11: not a number: 'x' in frame 2");
  CHECK_FALSE(lone_cr_as_newline(lf).has_value());
  CHECK_FALSE(lone_cr_as_newline("a\r\nb\r\n").has_value());
  CHECK_FALSE(lone_cr_as_newline("a\rb\nc").has_value());
  CHECK(lone_cr_as_newline("a\rb\r\rc\r") == std::string("a\nb\n\nc\n"));
}

TEST_CASE("bvh: number syntax accepted in frame rows") {
  std::string text = std::string(kHierarchy) + "MOTION\nFrames: 2\nFrame Time: .0083333\n.5 -0 +2\n1E+2 -1.25e-3 7\n";
  Result<Motion> r = parse_bvh(text, "num.bvh");
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  CHECK(r->frame_time == 0.0083333);
  const double expected[] = {0.5, -0.0, 2, 100, -1.25e-3, 7};
  for (int i = 0; i < 6; ++i) CHECK(same_bits(r->values[static_cast<std::size_t>(i)], expected[i]));
  CHECK(error_of(std::string(kHierarchy) + "MOTION\nFrames: 1\nFrame Time: 0.01\n1 2 3x\n") ==
        "mem.bvh:10: not a number: '3x' in frame 1");
  CHECK(error_of(std::string(kHierarchy) + "MOTION\nFrames: 1\nFrame Time: 0.01\n1 2 1e999\n") ==
        "mem.bvh:10: non-finite value '1e999' in frame 1");
  // Too small for a double: 0, as strtod reads it (not "non-finite").
  Result<Motion> tiny = parse_bvh(std::string(kHierarchy) + "MOTION\nFrames: 1\nFrame Time: 0.01\n1e-400 2 -3e-999\n", "tiny.bvh");
  REQUIRE_MESSAGE(tiny.ok(), tiny.status().ToString());
  CHECK(tiny->values == std::vector<double>{0, 2, 0});
  CHECK(error_of(std::string(kHierarchy) + "MOTION\nFrames: 1\nFrame Time: 0.01\n1 2 +-3\n") ==
        "mem.bvh:10: not a number: '+-3' in frame 1");
  // Finite but beyond any capture (1e308 used to be stored, its positions
  // overflowing only in forward kinematics, far from this line).
  CHECK(error_of(std::string(kHierarchy) + "MOTION\nFrames: 2\nFrame Time: 0.01\n1 2 3\n4 -1.5e10 6\n") ==
        "mem.bvh:11: value '-1.5e10' in frame 2 is beyond +-1e+09");
  CHECK(error_of(std::string(kHierarchy) + "MOTION\nFrames: 1\nFrame Time: 0.01\n1 2 1e308\n") ==
        "mem.bvh:10: value '1e308' in frame 1 is beyond +-1e+09");
  CHECK(parse_bvh(std::string(kHierarchy) + "MOTION\nFrames: 1\nFrame Time: 0.01\n1e9 -1e9 36000\n", "ok.bvh").ok());
  CHECK(error_of("HIERARCHY\nROOT A\n{\n OFFSET 0 2e9 0\n CHANNELS 1 Xrotation\n}\nMOTION\nFrames: 1\nFrame Time: 0.01\n1\n") ==
        "mem.bvh:4: OFFSET value '2e9' is beyond +-1e+09");
}

TEST_CASE("bvh: a UTF-8 byte-order mark and CHANNELS 0 joints are accepted") {
  std::string text =
      "\xEF\xBB\xBFHIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 1 Yrotation\nJOINT B\n{\nOFFSET 0 1 0\nCHANNELS 0\n"
      "JOINT C\n{\nOFFSET 0 1 0\nCHANNELS 1 Zrotation\n}\n}\n}\nMOTION\nFrames: 1\nFrame Time: 0.5\n4 5\n";
  Result<Motion> r = parse_bvh(text, "bom.bvh");
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  REQUIRE(r->joints.size() == 3);
  CHECK(r->joints[1].channels.empty());
  CHECK(r->joints[1].channel_begin == 1);
  CHECK(r->joints[2].channel_begin == 1);
  CHECK(r->joints[2].parent == 1);
  CHECK(r->values == std::vector<double>{4, 5});
  // A mark alone on the first line (the hierarchy starts on the next).
  Result<Motion> own_line = parse_bvh("\xEF\xBB\xBF\r\n" + text.substr(3), "bom2.bvh");
  REQUIRE_MESSAGE(own_line.ok(), own_line.status().ToString());
  CHECK(own_line->values == r->values);
}

TEST_CASE("bvh: joint names of several words (3ds Max Biped), with '{' on their line or the next") {
  std::string text =
      "HIERARCHY\nROOT Bip01\n{\nOFFSET 0 0 0\nCHANNELS 1 Yrotation\nJOINT Bip01  L\tThigh\n{\nOFFSET 0 1 0\n"
      "CHANNELS 1 Zrotation\nJOINT Bip01 L Calf {\nOFFSET 0 1 0\nCHANNELS 1 Xrotation\nEnd Site\n{\nOFFSET 0 1 0\n}\n"
      "}\n}\n}\nMOTION\nFrames: 1\nFrame Time: 0.5\n1 2 3\n";
  Result<Motion> r = parse_bvh(text, "biped.bvh");
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  REQUIRE(r->joints.size() == 3);
  CHECK(r->joints[0].name == "Bip01");
  CHECK(r->joints[1].name == "Bip01 L Thigh");  // blanks between words become one space
  CHECK(r->joints[2].name == "Bip01 L Calf");
  CHECK(r->joints[2].parent == 1);
  CHECK(r->joints[2].has_end_site);
  CHECK(r->values == std::vector<double>{1, 2, 3});
  // The writer keeps the names; reading its output gives the same motion.
  auto written = write_bvh(*r);
  REQUIRE(written.ok());
  CHECK(written->find("JOINT Bip01 L Calf\n") != std::string::npos);
  auto again = parse_bvh(*written, "again.bvh");
  REQUIRE(again.ok());
  for (std::size_t j = 0; j < 3; ++j) CHECK(again->joints[j].name == r->joints[j].name);
  // A word that is a keyword may be part of a name ("Tail End")...
  Result<Motion> tail = parse_bvh(
      "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\nJOINT Tail End\n{\nOFFSET 0 1 0\n"
      "CHANNELS 1 Yrotation\nEnd Site\n{\nOFFSET 0 1 0\n}\n}\n}\nMOTION\nFrames: 1\nFrame Time: 0.5\n1 2\n",
      "tail.bvh");
  REQUIRE_MESSAGE(tail.ok(), tail.status().ToString());
  CHECK(tail->joints[1].name == "Tail End");
  CHECK(tail->joints[1].has_end_site);
  // ...and a name still needs its '{': a structural keyword or '}' on its
  // line is reported as the missing '{', as before names could hold spaces.
  CHECK(error_of("HIERARCHY\nROOT A B\nOFFSET 0 0 0\n") == "mem.bvh:3: expected '{' after the joint name 'A B', got 'OFFSET'");
  const std::string head = "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n";
  CHECK(error_of(head + "JOINT B OFFSET 0 1 0\n") == "mem.bvh:6: expected '{' after the joint name 'B', got 'OFFSET'");
  CHECK(error_of(head + "JOINT B }\n") == "mem.bvh:6: expected '{' after the joint name 'B', got '}'");
  CHECK(error_of(head + "JOINT B CHANNELS 1 Yrotation\n") ==
        "mem.bvh:6: expected '{' after the joint name 'B', got 'CHANNELS'");
  CHECK(error_of(head + "JOINT B OFFSET 0 1 0\n{\n") == "mem.bvh:6: expected '{' after the joint name 'B', got 'OFFSET'");
  CHECK(error_of(head + "JOINT Tail End\nOFFSET 0 1 0\n") ==
        "mem.bvh:7: expected '{' after the joint name 'Tail End', got 'OFFSET'");
}

}  // namespace
}  // namespace mocapdb::io
