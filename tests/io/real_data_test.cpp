// Every real clip in the shared data folder (MOCAPDB_DATA): Bandai Namco
// datasets 1 and 2, CMU BVH and CMU ASF/AMC. Fails loudly if the folder is
// absent. Takes a few seconds (about 180 MB of BVH text read twice).
#include <doctest/doctest.h>

#include <algorithm>
#include <charconv>
#include <map>

#include "engine/io/asf_amc_reader.h"
#include "engine/io/bvh_reader.h"
#include "engine/io/bvh_writer.h"
#include "engine/io/motion_reader.h"
#include "io_test_util.h"
#include "test_support.h"

namespace mocapdb::io {
namespace {

namespace fs = std::filesystem;
using testing::same_bits;

std::vector<fs::path> files_with_extension(const fs::path& dir, const std::string& ext) {
  std::vector<fs::path> out;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (e.path().extension() == ext) out.push_back(e.path());
  }
  std::sort(out.begin(), out.end());
  return out;
}

// The "Frames:" number and the count of non-blank lines after "Frame Time:",
// found without the reader.
std::pair<std::uint64_t, std::uint64_t> header_and_row_count(const std::string& text) {
  std::size_t at = text.find("Frames:");
  REQUIRE(at != std::string::npos);
  std::uint64_t declared = 0;
  const char* p = text.data() + at + 7;
  while (*p == ' ' || *p == '\t') ++p;
  std::from_chars(p, text.data() + text.size(), declared);
  std::size_t pos = text.find('\n', text.find("Frame Time:")) + 1;
  std::uint64_t rows = 0;
  while (pos < text.size()) {
    std::size_t eol = text.find('\n', pos);
    if (eol == std::string::npos) eol = text.size();
    if (text.find_first_not_of(" \t\r", pos) < eol) ++rows;
    pos = eol + 1;
  }
  return {declared, rows};
}

void check_exact_round_trip(const Motion& m) {
  Result<std::string> text = write_bvh(m);
  REQUIRE_MESSAGE(text.ok(), text.status().ToString());
  Result<Motion> back = parse_bvh(*text, "written.bvh");
  REQUIRE_MESSAGE(back.ok(), back.status().ToString());
  REQUIRE(back->values.size() == m.values.size());
  CHECK(std::equal(m.values.begin(), m.values.end(), back->values.begin(), same_bits));
  for (std::size_t j = 0; j < m.joints.size(); ++j) {
    CHECK(back->joints[j].name == m.joints[j].name);
    CHECK(back->joints[j].channels == m.joints[j].channels);
    CHECK(std::equal(m.joints[j].offset.begin(), m.joints[j].offset.end(), back->joints[j].offset.begin(), same_bits));
  }
  CHECK(same_bits(back->frame_time, m.frame_time));
}

void check_bandai_folder(const fs::path& dir, std::size_t expected_files) {
  std::vector<fs::path> files = files_with_extension(dir, ".bvh");
  REQUIRE(files.size() == expected_files);
  double worst_static_offset = 0;  // position channels vs OFFSET, joints below Hips
  for (const fs::path& path : files) {
    CAPTURE(path.string());
    std::string text = testing::slurp(path);
    Result<Motion> r = parse_bvh(text, path.string());
    REQUIRE_MESSAGE(r.ok(), r.status().ToString());
    const Motion& m = *r;
    auto [declared, rows] = header_and_row_count(text);
    CHECK(m.frame_count == declared);
    CHECK(rows == declared);
    CHECK(m.fps() == doctest::Approx(30).epsilon(1e-4));
    REQUIRE(m.joints.size() == 22);  // joint_Root + the 21 joints of the README
    CHECK(m.joints[0].name == "joint_Root");
    CHECK(m.joints[1].name == "Hips");
    CHECK(m.channel_count == 22 * 6);
    for (std::size_t j = 2; j < m.joints.size(); ++j) {
      for (std::uint64_t f = 0; f < m.frame_count; ++f) {
        for (std::size_t k = 0; k < 3; ++k) {
          double d = std::abs(m.frame(f)[m.joints[j].channel_begin + k] - m.joints[j].offset[k]);
          worst_static_offset = std::max(worst_static_offset, d);
        }
      }
    }
    check_exact_round_trip(m);
  }
  // The Bandai files store each joint's (constant) offset in its position
  // channels; they agree with OFFSET to rounding of the exporter.
  MESSAGE(dir.filename().string() << ": largest |position channel - OFFSET| below Hips = " << worst_static_offset);
  CHECK(worst_static_offset < 1e-3);
}

TEST_CASE("real data: every Bandai dataset-1 clip parses and round-trips exactly") {
  check_bandai_folder(testing::require_data_dir() / "bandai" / "dataset-1", 174);
}

TEST_CASE("real data: every Bandai dataset-2 clip parses and round-trips exactly") {
  check_bandai_folder(testing::require_data_dir() / "bandai" / "dataset-2", 1049);
}

TEST_CASE("real data: CMU BVH clips") {
  std::vector<fs::path> files = files_with_extension(testing::require_data_dir() / "cmu" / "bvh", ".bvh");
  REQUIRE(files.size() == 3);
  for (const fs::path& path : files) {
    CAPTURE(path.string());
    std::string text = testing::slurp(path);
    Result<Motion> r = read_motion_file(path);
    REQUIRE_MESSAGE(r.ok(), r.status().ToString());
    auto [declared, rows] = header_and_row_count(text);
    CHECK(r->frame_count == declared);
    CHECK(rows == declared);
    CHECK(r->joints.size() == 31);
    CHECK(r->fps() == doctest::Approx(120).epsilon(1e-4));
    CHECK(r->joints[1].channels == std::vector<Channel>{Channel::kZrotation, Channel::kYrotation, Channel::kXrotation});
    check_exact_round_trip(*r);
  }
}

std::uint64_t amc_frame_lines(const std::string& text) {
  std::uint64_t n = 0;
  std::size_t pos = 0;
  while (pos < text.size()) {
    std::size_t eol = std::min(text.find('\n', pos), text.size());
    std::string_view line(text.data() + pos, eol - pos);
    if (!line.empty() && std::all_of(line.begin(), line.end(), [](char c) { return c >= '0' && c <= '9'; })) ++n;
    pos = eol + 1;
  }
  return n;
}

TEST_CASE("real data: CMU ASF/AMC clips pair with their ASF and look like people") {
  const fs::path dir = testing::require_data_dir() / "cmu" / "asf-amc";
  std::vector<fs::path> amcs = files_with_extension(dir, ".amc");
  REQUIRE(amcs.size() == 6);
  REQUIRE(files_with_extension(dir, ".asf").size() == 5);
  const std::map<std::string, std::string> pairing = {
      {"backflip.amc", "backflip.asf"},   {"charleston1.amc", "charleston.asf"}, {"charleston2.amc", "charleston.asf"},
      {"lambada.amc", "lambada.asf"},     {"pirouette.amc", "pirouette.asf"},    {"zombie.amc", "zombie.asf"}};
  for (const fs::path& amc : amcs) {
    CAPTURE(amc.string());
    Result<fs::path> asf = find_asf_for_amc(amc);
    REQUIRE(asf.ok());
    CHECK(asf->filename().string() == pairing.at(amc.filename().string()));
    Result<Motion> r = read_motion_file(amc);
    REQUIRE_MESSAGE(r.ok(), r.status().ToString());
    const Motion& m = *r;
    CHECK(m.frame_count == amc_frame_lines(testing::slurp(amc)));
    CHECK(m.joints.size() == 31);  // root + 30 bones
    CHECK(m.channel_count == 62);
    CHECK(m.fps() == 120);
    CHECK(m.metres_per_unit == doctest::Approx(0.0254 / 0.45));
    // Rest pose (all channels 0) height from toes to head, in metres.
    Motion rest = m;
    std::fill(rest.values.begin(), rest.values.end(), 0.0);
    std::vector<double> p = testing::world_positions(rest, 0);
    double lo = 1e9, hi = -1e9;
    for (std::size_t j = 0; j < m.joints.size(); ++j) {
      lo = std::min(lo, p[j * 3 + 1]);
      hi = std::max(hi, p[j * 3 + 1]);
    }
    double height = (hi - lo) * m.metres_per_unit;
    CHECK(height > 1.3);
    CHECK(height < 2.0);
    // The baked BVH export keeps every joint position.
    Result<std::string> text = write_bvh(m);
    REQUIRE(text.ok());
    Result<Motion> back = parse_bvh(*text, "baked.bvh");
    REQUIRE(back.ok());
    double worst = 0;
    for (std::uint64_t f = 0; f < m.frame_count; f += 7) {
      std::vector<double> a = testing::world_positions(m, f);
      std::vector<double> b = testing::world_positions(*back, f);
      for (std::size_t i = 0; i < a.size(); ++i) worst = std::max(worst, std::abs(a[i] - b[i]));
    }
    CHECK(worst < 1e-9);
  }
}

}  // namespace
}  // namespace mocapdb::io
