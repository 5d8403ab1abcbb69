// Real data (../shared/data): every Bandai and CMU clip maps onto the
// canonical skeleton with plausible metric heights and symmetric limbs.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <map>

#include "engine/io/asf_amc_reader.h"
#include "engine/io/bvh_reader.h"
#include "engine/skeleton/skeleton.h"
#include "test_support.h"

using namespace mocapdb;
using skeleton::CanonicalJoint;
using J = skeleton::CanonicalJoint;
namespace fs = std::filesystem;

namespace {

struct Measured {
  skeleton::JointMapping mapping;
  skeleton::BodyScale scale;
  std::array<double, skeleton::kCanonicalJointCount * 3> pose{};  // frame 0, file units
};

double bone(const Measured& m, J a, J b) {
  const double* p = m.pose.data();
  const int i = skeleton::index_of(a) * 3, k = skeleton::index_of(b) * 3;
  return std::sqrt(std::pow(p[i] - p[k], 2) + std::pow(p[i + 1] - p[k + 1], 2) + std::pow(p[i + 2] - p[k + 2], 2));
}

Measured measure(const io::Motion& motion, const std::string& name) {
  Measured out;
  REQUIRE_MESSAGE(skeleton::validate_motion(motion, name).ok(), name);
  auto map = skeleton::map_to_canonical(motion, name);
  REQUIRE_MESSAGE(map.ok(), map.status().ToString());
  out.mapping = *map;
  auto scale = skeleton::estimate_body_scale(motion, *map, name);
  REQUIRE_MESSAGE(scale.ok(), scale.status().ToString());
  out.scale = *scale;
  std::vector<double> world(motion.joints.size() * 3);
  skeleton::canonical_positions(motion, *map, 0, world.data(), out.pose.data());
  return out;
}

// Left and right limb bones agree within `tolerance` (relative).
void check_symmetric(const Measured& m, const std::string& name, double tolerance) {
  const std::pair<J, J> left[] = {{J::kLeftShoulder, J::kLeftElbow}, {J::kLeftElbow, J::kLeftWrist},
                                  {J::kLeftHip, J::kLeftKnee}, {J::kLeftKnee, J::kLeftAnkle}};
  for (const auto& [a, b] : left) {
    const double l = bone(m, a, b);
    const double r = bone(m, skeleton::mirror_joint(a), skeleton::mirror_joint(b));
    CHECK_MESSAGE(std::abs(l - r) <= tolerance * std::max(l, r),
                  name << ": " << skeleton::canonical_name(a) << "->" << skeleton::canonical_name(b) << " " << l
                       << " vs " << r);
  }
}

void check_plausible_metres(const Measured& m, const std::string& name) {
  CHECK_MESSAGE(m.scale.height_m >= 1.4, name << " height " << m.scale.height_m);
  CHECK_MESSAGE(m.scale.height_m <= 2.1, name << " height " << m.scale.height_m);
  CHECK_MESSAGE(std::string(m.scale.up_axis_name) == "+Y", name);
  const double thigh = bone(m, J::kLeftHip, J::kLeftKnee) * m.scale.metres_per_unit;
  const double shin = bone(m, J::kLeftKnee, J::kLeftAnkle) * m.scale.metres_per_unit;
  const double upper_arm = bone(m, J::kLeftShoulder, J::kLeftElbow) * m.scale.metres_per_unit;
  CHECK_MESSAGE((thigh > 0.3 && thigh < 0.6), name << " thigh " << thigh << " m");
  CHECK_MESSAGE((shin > 0.3 && shin < 0.6), name << " shin " << shin << " m");
  CHECK_MESSAGE((upper_arm > 0.2 && upper_arm < 0.45), name << " upper arm " << upper_arm << " m");
}

std::vector<fs::path> files_with_extension(const fs::path& dir, const std::string& ext) {
  std::vector<fs::path> out;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (e.path().extension() == ext) out.push_back(e.path());
  }
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace

TEST_CASE("real data: every Bandai clip maps (bandai table), ~1.6-1.8 m in cm units, symmetric limbs") {
  const fs::path data = testing::require_data_dir();
  size_t clips = 0;
  double min_h = 1e9, max_h = 0;
  for (const char* set : {"dataset-1", "dataset-2"}) {
    for (const fs::path& file : files_with_extension(data / "bandai" / set, ".bvh")) {
      auto motion = io::read_bvh_file(file);
      REQUIRE_MESSAGE(motion.ok(), motion.status().ToString());
      const Measured m = measure(*motion, file.filename().string());
      CHECK(m.mapping.convention == "bandai");
      CHECK(m.scale.metres_per_unit == 0.01);
      check_plausible_metres(m, file.filename().string());
      check_symmetric(m, file.filename().string(), 0.03);
      min_h = std::min(min_h, m.scale.height_m), max_h = std::max(max_h, m.scale.height_m);
      ++clips;
    }
  }
  CHECK(clips == 174 + 1049);
  MESSAGE("Bandai clips " << clips << ", estimated heights " << min_h << " .. " << max_h << " m");
}

TEST_CASE("real data: CMU BVH clips map (cmu_bvh), unit inferred as inch/0.45, plausible metres") {
  const fs::path data = testing::require_data_dir();
  auto files = files_with_extension(data / "cmu" / "bvh", ".bvh");
  CHECK(files.size() == 3);
  for (const fs::path& file : files) {
    auto motion = io::read_bvh_file(file);
    REQUIRE_MESSAGE(motion.ok(), motion.status().ToString());
    const Measured m = measure(*motion, file.filename().string());
    CHECK(m.mapping.convention == "cmu_bvh");
    CHECK(m.scale.metres_per_unit == doctest::Approx(0.0254 / 0.45));
    CHECK_FALSE(m.scale.metres_inferred_from_prior);
    check_plausible_metres(m, file.filename().string());
    check_symmetric(m, file.filename().string(), 0.05);
    MESSAGE(file.filename().string() << ": height " << m.scale.height_m << " m");
  }
}

TEST_CASE("real data: CMU ASF/AMC clips map (cmu_asf) with the ASF unit, plausible metres") {
  const fs::path data = testing::require_data_dir();
  auto files = files_with_extension(data / "cmu" / "asf-amc", ".amc");
  CHECK(files.size() == 6);
  for (const fs::path& amc : files) {
    auto asf = io::find_asf_for_amc(amc);
    REQUIRE_MESSAGE(asf.ok(), asf.status().ToString());
    auto motion = io::read_asf_amc_files(*asf, amc);
    REQUIRE_MESSAGE(motion.ok(), motion.status().ToString());
    const Measured m = measure(*motion, amc.filename().string());
    CHECK(m.mapping.convention == "cmu_asf");
    CHECK(m.scale.metres_per_unit == doctest::Approx(motion->metres_per_unit));
    check_plausible_metres(m, amc.filename().string());
    // The CMU ASF skeletons are fitted to markers per subject and are not
    // symmetric: the files themselves give e.g. lhumerus 4.05 vs rhumerus 3.74
    // (backflip.asf), 8 %. 10 % still catches a wrong mapping or unit.
    check_symmetric(m, amc.filename().string(), 0.10);
    MESSAGE(amc.filename().string() << ": height " << m.scale.height_m << " m");
  }
}

TEST_CASE("real data: under a namespace no table knows, the structural fallback picks the tables' joints") {
  // The oracle is the name table: the same skeletons with "Rig:" before every
  // joint name leave only the fallback, which must pick the same 16 joints.
  const fs::path data = testing::require_data_dir();
  size_t compared = 0;
  const auto compare = [&compared](io::Motion motion, const std::string& name) {
    auto by_table = skeleton::map_to_canonical(motion, name);
    REQUIRE_MESSAGE(by_table.ok(), by_table.status().ToString());
    for (auto& joint : motion.joints) joint.name = "Rig:" + joint.name;
    auto by_structure = skeleton::map_to_canonical(motion, name);
    REQUIRE_MESSAGE(by_structure.ok(), by_structure.status().ToString());
    CHECK(by_structure->convention == "generic");
    for (int c = 0; c < skeleton::kCanonicalJointCount; ++c) {
      CHECK_MESSAGE(by_structure->joint_index[c] == by_table->joint_index[c],
                    name << " " << skeleton::canonical_name(skeleton::joint_at(c)) << ": "
                         << motion.joints[by_structure->joint_index[c]].name << " vs "
                         << motion.joints[by_table->joint_index[c]].name);
    }
    ++compared;
  };
  std::vector<fs::path> files = {data / "bandai" / "dataset-1" / "dataset-1_walk_normal_001.bvh",
                                 data / "bandai" / "dataset-2" / "dataset-2_wave-left-hand_active_001.bvh"};
  for (const fs::path& file : files_with_extension(data / "cmu" / "bvh", ".bvh")) files.push_back(file);
  for (const fs::path& file : files) {
    auto motion = io::read_bvh_file(file);
    REQUIRE_MESSAGE(motion.ok(), motion.status().ToString());
    compare(std::move(*motion), file.filename().string());
  }
  // CMU's ASF names ("lhumerus", "rfoot": the side glued on) the same way.
  for (const fs::path& amc : files_with_extension(data / "cmu" / "asf-amc", ".amc")) {
    auto asf = io::find_asf_for_amc(amc);
    REQUIRE_MESSAGE(asf.ok(), asf.status().ToString());
    auto motion = io::read_asf_amc_files(*asf, amc);
    REQUIRE_MESSAGE(motion.ok(), motion.status().ToString());
    compare(std::move(*motion), amc.filename().string());
  }
  CHECK(compared == 2 + 3 + 6);
}
