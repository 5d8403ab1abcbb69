// ASF/AMC reader: the tiny hand-written skeleton with known values, the CMU
// viewer's rotation convention, units, every bad-input case with its exact
// message, and the ASF pairing rule.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iterator>
#include <string>

#include "engine/io/asf_amc_reader.h"
#include "engine/io/bvh_reader.h"
#include "engine/io/file_text.h"
#include "engine/io/motion_reader.h"
#include "io_test_util.h"
#include "test_support.h"

namespace mocapdb::io {
namespace {

using testing::fixture;
using testing::slurp;

constexpr double kR2D = 180.0 / M_PI;

// 1-based line of the first occurrence of `needle` in `text`.
std::uint64_t line_of(const std::string& text, const std::string& needle) {
  std::size_t at = text.find(needle);
  REQUIRE(at != std::string::npos);
  return 1 + static_cast<std::uint64_t>(std::count(text.begin(), text.begin() + static_cast<std::ptrdiff_t>(at), '\n'));
}

Result<Motion> read_tiny(const std::string& amc) {
  return read_asf_amc_files(fixture("bad/tiny.asf"), fixture("bad/" + amc));
}

TEST_CASE("asf/amc: tiny skeleton gives the known joints, channels and values") {
  Result<Motion> r = read_tiny("tiny.amc");
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  const Motion& m = *r;
  CHECK(m.format == SourceFormat::kAsfAmc);
  REQUIRE(m.joints.size() == 4);
  const char* names[] = {"root", "hip", "knee", "spine"};
  const std::int32_t parents[] = {-1, 0, 1, 0};
  for (std::size_t j = 0; j < 4; ++j) {
    CHECK(m.joints[j].name == names[j]);
    CHECK(m.joints[j].parent == parents[j]);
  }
  using C = Channel;
  CHECK(m.joints[0].channels ==
        std::vector<C>{C::kXposition, C::kYposition, C::kZposition, C::kZrotation, C::kYrotation, C::kXrotation});
  CHECK(m.joints[1].channels == std::vector<C>{C::kZrotation, C::kYrotation, C::kXrotation});
  CHECK(m.joints[2].channels == std::vector<C>{C::kXrotation});
  CHECK(m.joints[3].channels.empty());
  CHECK(m.joints[1].channel_begin == 6);
  CHECK(m.joints[2].channel_begin == 9);
  CHECK(m.joints[3].channel_begin == 10);
  CHECK(m.channel_count == 10);
  CHECK(m.joints[1].offset == std::array<double, 3>{0, 0, 0});
  CHECK(m.joints[2].offset == std::array<double, 3>{0, -2, 0});
  CHECK(m.joints[3].offset == std::array<double, 3>{0, 0, 0});
  CHECK_FALSE(m.joints[1].has_end_site);
  CHECK(m.joints[2].has_end_site);
  CHECK(m.joints[2].end_site == std::array<double, 3>{0, -3, 0});
  CHECK(m.joints[3].end_site == std::array<double, 3>{0, 4, 0});
  const double c = std::cos(M_PI / 6), s = std::sin(M_PI / 6);
  const std::array<double, 9> rz30 = {c, -s, 0, s, c, 0, 0, 0, 1};
  for (int i = 0; i < 9; ++i) CHECK(m.joints[2].pre_rotation[i] == doctest::Approx(rz30[i]).epsilon(1e-15));
  CHECK(m.joints[1].pre_rotation == std::array<double, 9>{1, 0, 0, 0, 1, 0, 0, 0, 1});
  CHECK(m.frame_count == 2);
  CHECK(m.frame_time == 1.0 / 120);
  CHECK(m.metres_per_unit == 0.0254 / 0.45);
  CHECK(m.values == std::vector<double>{1, 2, 3, 30, 20, 10, 6, 5, 4, 7, 1.5, 2.5, 3.5, 31, 21, 11, 6.5, 5.5, 4.5, 8});
}

TEST_CASE("asf/amc: joint positions follow the CMU viewer (Rz*Ry*Rx, C*M*C^T)") {
  Result<Motion> r = read_tiny("tiny.amc");
  REQUIRE(r.ok());
  // Written out by hand from the viewer's update M_k+1 = M_k * C_k^-1 C_k+1 * Rz Ry Rx:
  // the knee sits at root + Rroot * Rhip * (hip direction * length).
  using testing::axis_rotation;
  using testing::mul;
  auto zyx = [](double z, double y, double x) {
    return mul(axis_rotation(2, z), mul(axis_rotation(1, y), axis_rotation(0, x)));
  };
  testing::M3 g = mul(zyx(30, 20, 10), zyx(6, 5, 4));
  std::vector<double> pos = testing::world_positions(*r, 0);
  CHECK(pos[6] == doctest::Approx(1 + g[1] * -2).epsilon(1e-12));
  CHECK(pos[7] == doctest::Approx(2 + g[4] * -2).epsilon(1e-12));
  CHECK(pos[8] == doctest::Approx(3 + g[7] * -2).epsilon(1e-12));
}

TEST_CASE("asf/amc: :RADIANS values are converted to degrees, positions are not") {
  Result<Motion> r = read_tiny("tiny_radians.amc");
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  const std::vector<double> expected = {1, 2, 3, 1 * kR2D, -0.25 * kR2D, 0.5 * kR2D, 0.5 * kR2D, 0, 0, -kR2D};
  REQUIRE(r->values.size() == expected.size());
  for (std::size_t i = 0; i < expected.size(); ++i) CHECK(r->values[i] == doctest::Approx(expected[i]).epsilon(1e-15));
}

TEST_CASE("asf/amc: bad AMC fixtures name the file, line and problem") {
  const std::string asf = fixture("bad/tiny.asf").string();
  struct Case {
    const char* file;
    std::string where_and_problem;
  };
  const Case cases[] = {
      {"tiny_unknown_bone.amc", ":12: bone 'elbow' is not in the ASF " + asf},
      {"tiny_missing_bone.amc", ":8: frame 2 lacks bone 'hip'"},
      {"tiny_wrong_count.amc", ":10: bone 'hip' has 2 values, expected 3"},
      {"tiny_nan.amc", ":10: non-finite value 'nan' for bone 'hip'"},
      {"tiny_frame_gap.amc", ":8: frame number 3 does not follow frame 1"},
      {"tiny_empty.amc", ":1: empty AMC file"},
  };
  for (const Case& c : cases) {
    CAPTURE(c.file);
    Result<Motion> r = read_tiny(c.file);
    REQUIRE_FALSE(r.ok());
    CHECK(r.status().IsInvalidArgument());
    CHECK(r.status().message() == fixture(std::string("bad/") + c.file).string() + c.where_and_problem);
  }
}

TEST_CASE("asf/amc: bad ASF fixtures name the file, line and problem") {
  struct Case {
    const char* file;
    const char* line_text;  // the line the error must point at
    const char* problem;
  };
  const Case cases[] = {
      {"length_dof.asf", "dof rx l", "length dof 'l' is not supported (Motion has no bone-length channel)"},
      {"unknown_dof.asf", "dof rq", "unknown dof 'rq'"},
      {"hierarchy_unknown_bone.asf", "hip knee ankle", ":hierarchy names unknown bone 'ankle'"},
      {"unattached_bone.asf", "begin\n     id 3", "bone 'spine' is not attached in :hierarchy"},
  };
  for (const Case& c : cases) {
    CAPTURE(c.file);
    std::filesystem::path path = fixture(std::string("bad/") + c.file);
    Result<Motion> r = read_asf_amc_files(path, fixture("bad/tiny.amc"));
    REQUIRE_FALSE(r.ok());
    CHECK(r.status().IsInvalidArgument());
    std::uint64_t line = line_of(slurp(path), c.line_text);
    CHECK(r.status().message() == path.string() + ":" + std::to_string(line) + ": " + c.problem);
  }
  std::filesystem::path truncated = fixture("bad/truncated.asf");
  Result<Motion> r = read_asf_amc_files(truncated, fixture("bad/tiny.amc"));
  REQUIRE_FALSE(r.ok());
  std::string text = slurp(truncated);
  auto last_line = 1 + std::count(text.begin(), text.end(), '\n');
  CHECK(r.status().message() == truncated.string() + ":" + std::to_string(last_line) +
                                    ": unexpected end of file inside a bone (missing 'end')");
}

std::string error_of(std::string_view asf, std::string_view amc) {
  Result<Motion> r = parse_asf_amc(asf, amc, "s.asf", "m.amc");
  REQUIRE_FALSE(r.ok());
  CHECK(r.status().IsInvalidArgument());
  return r.status().message();
}

TEST_CASE("asf/amc: in-memory structural errors") {
  const std::string asf = slurp(fixture("bad/tiny.asf"));
  const std::string head = ":FULLY-SPECIFIED\n:DEGREES\n";
  const std::string frame = "root 1 2 3 10 20 30\nhip 4 5 6\nknee 7\n";
  CHECK(error_of(asf, head + "root 1 2 3 4 5 6\n") == "m.amc:3: bone data before the first frame number: 'root'");
  CHECK(error_of(asf, head + "1\n" + frame + "knee 8\n") == "m.amc:7: bone 'knee' appears twice in frame 1");
  CHECK(error_of(asf, head + "1\nknee 7 8\n") == "m.amc:4: bone 'knee' has more than 1 values");
  CHECK(error_of(asf, head + "1\nknee x\n") == "m.amc:4: not a number: 'x' for bone 'knee'");
  CHECK(error_of(asf, head) == "m.amc:3: AMC file ends before its first frame");
  CHECK(error_of(asf, head + "1 2\n") == "m.amc:3: unexpected '2' after the frame number");
  CHECK(error_of(asf, "\x01\x02garbage\n1\n") == "m.amc:1: bone data before the first frame number: '\\x01\\x02garbage'");
  CHECK(error_of("", head) == "s.asf:1: empty ASF file");
  CHECK(error_of("\x7f" "ELF\x02\x01", head) == "s.asf:1: expected an ASF keyword such as :version or :root, got '\\x7fELF\\x02\\x01'");
  CHECK(error_of(":root\n order TX TY TZ RX RY RZ\n:bonedata\n", head) == "s.asf:4: missing :hierarchy section");
  CHECK(error_of(":bonedata\n:hierarchy\n", head) == "s.asf:3: missing :root section");
  std::string bad_axis = asf;
  bad_axis.replace(bad_axis.find("axis 0 0 30 XYZ"), 15, "axis 0 0 30 XXY");
  CHECK(error_of(bad_axis, head).find("axis order must be a permutation of XYZ, got 'XXY'") != std::string::npos);
  std::string twice = asf;
  twice.replace(twice.find("    hip knee\n"), 13, "    hip knee\n    spine knee\n");
  CHECK(error_of(twice, head).find("bone 'knee' is given two parents") != std::string::npos);
  std::string translate = asf;
  translate.replace(translate.find("    dof rx\n"), 11, "    dof rx tx\n");
  CHECK(error_of(translate, head).find("translation dof 'tx' on a bone is not supported") != std::string::npos);
}

TEST_CASE("asf/amc: a UTF-8 byte-order mark on either file reads as without it") {
  const std::string asf = slurp(fixture("bad/tiny.asf"));
  const std::string amc = ":FULLY-SPECIFIED\n:DEGREES\n1\nroot 1 2 3 10 20 30\nhip 4 5 6\nknee 7\n";
  const std::string bom = "\xEF\xBB\xBF";
  Result<Motion> plain = parse_asf_amc(asf, amc, "s.asf", "m.amc");
  REQUIRE_MESSAGE(plain.ok(), plain.status().ToString());
  Result<Motion> marked = parse_asf_amc(bom + asf, bom + amc, "s.asf", "m.amc");
  REQUIRE_MESSAGE(marked.ok(), marked.status().ToString());
  CHECK(marked->values == plain->values);
  CHECK(marked->joints.size() == plain->joints.size());
  // Line numbers still count from the mark's line.
  CHECK(error_of(bom + asf, bom + ":DEGREES\n1\nknee x\n") == "m.amc:3: not a number: 'x' for bone 'knee'");
}

TEST_CASE("asf/amc: :SAMPLES-PER-SECOND sets the frame time; bones may come in any order") {
  const std::string asf = slurp(fixture("bad/tiny.asf"));
  Result<Motion> r = parse_asf_amc(asf, ":FULLY-SPECIFIED\n:SAMPLES-PER-SECOND 60\n:DEGREES\n7\nknee 1\nhip 2 3 4\nroot 5 6 7 8 9 10\n",
                                   "s.asf", "m.amc");
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  CHECK(r->frame_time == 1.0 / 60);
  CHECK(r->values == std::vector<double>{5, 6, 7, 10, 9, 8, 4, 3, 2, 1});
  // The BVH Frame Time's bounds (10 kHz to a frame a minute) hold here too.
  for (const char* rate : {"1e-300", "20000"}) {
    Result<Motion> bad = parse_asf_amc(
        asf, std::string(":SAMPLES-PER-SECOND ") + rate + "\n:DEGREES\n7\nknee 1\nhip 2 3 4\nroot 5 6 7 8 9 10\n",
        "s.asf", "m.amc");
    REQUIRE_FALSE(bad.ok());
    CHECK(bad.status().message().find("m.amc:1: :SAMPLES-PER-SECOND " + std::string(rate) + " is outside") == 0);
  }
}

TEST_CASE("asf/amc: files whose lines end in CR alone read as LF files") {
  const std::string asf = slurp(fixture("bad/tiny.asf"));
  const std::string amc = slurp(fixture("bad/tiny.amc"));
  auto cr_only = [](std::string text) {
    std::string out;
    for (std::size_t i = 0; i < text.size(); ++i) {
      if (text[i] == '\r' && i + 1 < text.size() && text[i + 1] == '\n') continue;
      out += text[i] == '\n' ? '\r' : text[i];
    }
    return out;
  };
  Result<Motion> lf = parse_asf_amc(asf, amc, "t.asf", "t.amc");
  Result<Motion> cr = parse_asf_amc(cr_only(asf), cr_only(amc), "t.asf", "t.amc");
  REQUIRE(lf.ok());
  REQUIRE_MESSAGE(cr.ok(), cr.status().ToString());
  CHECK(cr->values == lf->values);
  CHECK(cr->joints.size() == lf->joints.size());
  std::string bad = cr_only(amc);
  const std::size_t at = bad.find("knee");
  REQUIRE(at != std::string::npos);
  bad.replace(at, 4, "kne3");
  Result<Motion> r = parse_asf_amc(asf, bad, "t.asf", "t.amc");
  REQUIRE_FALSE(r.ok());
  CHECK(r.status().message().find("t.amc:" + std::to_string(line_of(amc, "knee")) + ": bone 'kne3'") == 0);
}

TEST_CASE("asf/amc: numbers beyond any capture, and a vanishing length unit, are refused with their line") {
  const std::string asf = slurp(fixture("bad/tiny.asf"));
  const std::string amc = ":DEGREES\n1\nknee 1\nhip 2 3 4\nroot 5 6 7 8 9 10\n";
  REQUIRE(parse_asf_amc(asf, amc, "s.asf", "m.amc").ok());
  std::string big = amc;
  big.replace(big.find("hip 2"), 5, "hip 3e12");
  Result<Motion> r = parse_asf_amc(asf, big, "s.asf", "m.amc");
  REQUIRE_FALSE(r.ok());
  CHECK(r.status().message() == "m.amc:4: value '3e12' for bone 'hip' is beyond +-1e+09");
  std::string units = asf;
  const std::size_t at = units.find("length");
  REQUIRE(at != std::string::npos);
  const std::size_t eol = units.find('\n', at);
  units.replace(at, eol - at, "length 1e-300");
  r = parse_asf_amc(units, amc, "s.asf", "m.amc");
  REQUIRE_FALSE(r.ok());
  CHECK(r.status().message() ==
        "s.asf:" + std::to_string(line_of(asf, "length")) + ": units length must be at least 1e-06");
}

TEST_CASE("asf/amc: limits on bones, depth and frames") {
  const std::string asf = slurp(fixture("bad/tiny.asf"));
  ReaderLimits limits;
  limits.max_joints = 3;
  Result<Motion> r = parse_asf_amc(asf, "1\n", "s.asf", "m.amc", limits);
  REQUIRE_FALSE(r.ok());
  CHECK(r.status().message().find("more bones than the limit of 3") != std::string::npos);
  limits = {};
  limits.max_depth = 2;
  r = parse_asf_amc(asf, "1\n", "s.asf", "m.amc", limits);
  REQUIRE_FALSE(r.ok());
  CHECK(r.status().message().find("hierarchy deeper than the limit of 2") != std::string::npos);
  limits = {};
  limits.max_frames = 1;
  r = read_asf_amc_files(fixture("bad/tiny.asf"), fixture("bad/tiny.amc"), limits);
  REQUIRE_FALSE(r.ok());
  CHECK(r.status().message() == fixture("bad/tiny.amc").string() + ":8: more frames than the limit of 1");
}

TEST_CASE("asf/amc: an AMC pairs with the ASF whose stem is its longest prefix") {
  testing::TempDir dir;
  for (const char* name : {"01.asf", "0.asf", "01_0.txt", "charleston.asf", "zz.asf"}) {
    std::ofstream(dir / name) << "x";
  }
  std::filesystem::create_directory(dir / "01_01.asf");  // a folder, not a skeleton
  auto found = find_asf_for_amc(dir / "01_01.amc");
  REQUIRE(found.ok());
  CHECK(found->filename() == "01.asf");
  CHECK(find_asf_for_amc(dir / "02_05.amc")->filename() == "0.asf");
  CHECK(find_asf_for_amc(dir / "charleston1.amc")->filename() == "charleston.asf");
  auto missing = find_asf_for_amc(dir / "lambada.amc");
  REQUIRE_FALSE(missing.ok());
  CHECK(missing.status().IsNotFound());
  CHECK(missing.status().message().find((dir / "lambada.amc").string()) == 0);
  auto no_dir = find_asf_for_amc(dir / "nope" / "x.amc");
  CHECK(no_dir.status().code() == Status::Code::kIOError);
}

TEST_CASE("read_motion_file dispatches on the extension") {
  CHECK(read_motion_file(fixture("bad/tiny_two_joints.bvh")).ok());
  CHECK(read_motion_file(fixture("bad/tiny.amc")).ok());  // pairs with tiny.asf
  CHECK(read_motion_file(fixture("bad/orphan.amc"), fixture("bad/tiny.asf")).ok());
  Result<Motion> orphan = read_motion_file(fixture("bad/orphan.amc"));
  CHECK(orphan.status().IsNotFound());
  CHECK(orphan.status().message().find("orphan.amc: no .asf file in") != std::string::npos);
  CHECK(read_motion_file(fixture("bad/tiny.asf")).status().IsInvalidArgument());
  CHECK(read_motion_file(fixture("cmu/README.md")).status().code() == Status::Code::kNotSupported);
  Result<Motion> absent = read_motion_file(fixture("bad/no_such_file.bvh"));
  CHECK(absent.status().code() == Status::Code::kIOError);
  CHECK(absent.status().message().find("no_such_file.bvh: cannot open: No such file or directory") != std::string::npos);
  CHECK(read_motion_file("/dev/null.bvh").status().code() == Status::Code::kIOError);
  CHECK(read_motion_file(fixture("bad")).status().code() == Status::Code::kNotSupported);
  CHECK(read_bvh_file("/dev/zero").status().message() == "/dev/zero: not a regular file");
  CHECK(read_bvh_file(fixture("bad")).status().message() == fixture("bad").string() + ": is a directory, not a file");
  CHECK(is_motion_file("a/B.BVH"));
  CHECK(is_motion_file("x.amc"));
  CHECK_FALSE(is_motion_file("x.asf"));
}

TEST_CASE("a file larger than ReaderLimits::max_file_bytes is refused before it is read") {
  testing::TempDir dir;
  ReaderLimits small;
  small.max_file_bytes = 100;
  const auto bvh = fixture("cmu/bvh/131_01.bvh");
  REQUIRE(std::filesystem::file_size(bvh) > 100);
  Result<Motion> refused = read_bvh_file(bvh, small);
  CHECK(refused.status().IsInvalidArgument());
  CHECK(refused.status().message() ==
        bvh.string() + ": larger than 100 bytes: not read");
  small.max_file_bytes = std::filesystem::file_size(bvh);
  CHECK(read_bvh_file(bvh, small).ok());  // the bound itself is allowed
  // A sparse file past the default bound (no disk used): refused at once, not read for minutes.
  const auto huge = dir / "huge.bvh";
  { std::ofstream(huge) << "HIERARCHY\n"; }
  std::filesystem::resize_file(huge, ReaderLimits{}.max_file_bytes + 1);
  Result<Motion> big = read_motion_file(huge);
  CHECK(big.status().IsInvalidArgument());
  CHECK(big.status().message().find("huge.bvh: larger than 2147483648 bytes") != std::string::npos);
  CHECK(read_asf_amc_files(fixture("bad/tiny.asf"), huge).status().message().find("larger than") != std::string::npos);
  // A file whose size says 0 (as /proc's do) is refused once the bytes read pass the bound.
  REQUIRE(std::filesystem::file_size("/proc/self/maps") == 0);
  auto grown = read_file_text("/proc/self/maps", 10);
  CHECK(grown.status().IsInvalidArgument());
  CHECK(grown.status().message() == "/proc/self/maps: larger than 10 bytes: not read");
  CHECK(read_file_text("/proc/self/maps").ok());
}

}  // namespace
}  // namespace mocapdb::io

// Regression (fuzz_asf, CI): a skeleton with no degrees of freedom parsed,
// then write_bvh refused it. Now the reader rejects it like the BVH reader.
TEST_CASE("fuzz regression: an ASF without any degree of freedom is rejected") {
  std::ifstream f(std::string(MOCAPDB_SOURCE_DIR) + "/fuzz/regressions/asf/no_dof_skeleton.bin", std::ios::binary);
  REQUIRE(f.good());
  std::string input((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  auto nul = input.find('\0');
  REQUIRE(nul != std::string::npos);
  auto m = mocapdb::io::parse_asf_amc(input.substr(0, nul), input.substr(nul + 1), "fuzz.asf", "fuzz.amc");
  REQUIRE_FALSE(m.ok());
  CHECK(m.status().IsInvalidArgument());
  CHECK(m.status().message().find("fuzz.asf") != std::string::npos);
}
