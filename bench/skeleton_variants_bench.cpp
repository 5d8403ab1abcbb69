// bench_skeleton_variants: motion files rewritten as if captured on another
// skeleton — other joint placement and body proportions, the same motion —
// for bench/holdout_skeletons.sh, which queries a database with them.
//
//   bench_skeleton_variants OUT_DIR [GROUP=FACTOR]... FILE...
//
// GROUP names canonical joints whose translation from their source parent
// (the joint's offset, or its position channels where it has them) is
// multiplied by FACTOR in every frame:
//   shoulder  left/right shoulder (the socket's distance from the clavicle or
//             chest: shoulder width),
//   hip       left/right hip (pelvis width and the hip joints' height),
//   spine     chest (its height above the root),
//   arm       elbows and wrists (upper arm and forearm lengths),
//   leg       knees and ankles (thigh and shin lengths), and the root's own
//             translation (its height and path), so that the feet stay on
//             the floor as they would for a performer with those legs.
// Every rotation is kept, so the poses are the same; only where the joints
// sit changes. Output: OUT_DIR/<stem>.bvh (BVH whatever the input format).
// Prints, for the first file, each group's canonical bone length at frame 0
// before and after (forward kinematics): the rewrite checks itself.
// Bandai files are read from ../shared/data and written only to OUT_DIR,
// which must be outside the repository (their licence forbids derivatives in
// it).
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include "engine/io/bvh_writer.h"
#include "engine/io/motion_reader.h"
#include "engine/skeleton/canonical.h"
#include "engine/skeleton/forward_kinematics.h"
#include "engine/skeleton/joint_mapping.h"

namespace mocapdb::bench {
namespace {

using skeleton::CanonicalJoint;

const std::map<std::string, std::vector<CanonicalJoint>>& groups() {
  static const std::map<std::string, std::vector<CanonicalJoint>> kGroups = {
      {"shoulder", {CanonicalJoint::kLeftShoulder, CanonicalJoint::kRightShoulder}},
      {"hip", {CanonicalJoint::kLeftHip, CanonicalJoint::kRightHip}},
      {"spine", {CanonicalJoint::kChest}},
      {"arm", {CanonicalJoint::kLeftElbow, CanonicalJoint::kLeftWrist, CanonicalJoint::kRightElbow,
               CanonicalJoint::kRightWrist}},
      {"leg", {CanonicalJoint::kRoot, CanonicalJoint::kLeftKnee, CanonicalJoint::kLeftAnkle, CanonicalJoint::kRightKnee,
               CanonicalJoint::kRightAnkle}},
  };
  return kGroups;
}

// Multiplies joint j's local translation by `factor`: the offset axes that
// have no position channel, and every frame's position-channel values.
void scale_translation(io::Motion& motion, std::int32_t j, double factor) {
  io::JointDef& joint = motion.joints[j];
  bool channel_axis[3] = {false, false, false};
  for (std::size_t c = 0; c < joint.channels.size(); ++c) {
    const int axis = static_cast<int>(joint.channels[c]);
    if (axis > 2) continue;  // a rotation channel
    channel_axis[axis] = true;
    for (std::uint64_t f = 0; f < motion.frame_count; ++f) {
      motion.values[f * motion.channel_count + joint.channel_begin + c] *= factor;
    }
  }
  for (int axis = 0; axis < 3; ++axis) {
    if (!channel_axis[axis]) joint.offset[axis] *= factor;
  }
}

// Canonical bone length (joint to its canonical parent) at frame 0.
double bone_length(const io::Motion& motion, const skeleton::JointMapping& mapping, CanonicalJoint c) {
  std::vector<double> positions(motion.joints.size() * 3);
  skeleton::forward_kinematics(motion, 0, positions.data(), nullptr);
  const std::int32_t a = mapping.joint_index[skeleton::index_of(c)];
  const std::int32_t b = mapping.joint_index[skeleton::index_of(skeleton::canonical_parent(c))];
  double sum = 0;
  for (int k = 0; k < 3; ++k) sum += std::pow(positions[a * 3 + k] - positions[b * 3 + k], 2);
  return std::sqrt(sum);
}

int run(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: bench_skeleton_variants OUT_DIR [GROUP=FACTOR]... FILE...\n");
    return 2;
  }
  const std::filesystem::path out_dir = argv[1];
  std::map<std::string, double> factors;
  int first_file = 2;
  for (; first_file < argc; ++first_file) {
    const std::string arg = argv[first_file];
    const auto eq = arg.find('=');
    if (eq == std::string::npos) break;
    const std::string group = arg.substr(0, eq);
    char* end = nullptr;
    const double factor = std::strtod(arg.c_str() + eq + 1, &end);
    if (!groups().count(group) || *end != '\0' || !(factor > 0) || !std::isfinite(factor)) {
      std::fprintf(stderr, "bad variant \"%s\": GROUP=FACTOR, GROUP one of shoulder hip spine arm leg, FACTOR > 0\n",
                   arg.c_str());
      return 2;
    }
    factors[group] = factor;
  }
  std::filesystem::create_directories(out_dir);
  for (int a = first_file; a < argc; ++a) {
    Result<io::Motion> motion = io::read_motion_file(argv[a]);
    if (!motion.ok()) {
      std::fprintf(stderr, "%s\n", motion.status().ToString().c_str());
      return 1;
    }
    Result<skeleton::JointMapping> mapping = skeleton::map_to_canonical(*motion, argv[a]);
    if (!mapping.ok()) {
      std::fprintf(stderr, "%s\n", mapping.status().ToString().c_str());
      return 1;
    }
    const io::Motion before = *motion;
    for (const auto& [group, factor] : factors) {
      for (CanonicalJoint c : groups().at(group)) {
        scale_translation(*motion, mapping->joint_index[skeleton::index_of(c)], factor);
      }
    }
    if (a == first_file) {
      for (const auto& [group, factor] : factors) {
        const CanonicalJoint c = groups().at(group).back();  // never the root (no canonical parent)
        std::printf("%s: %s bone %.4f -> %.4f file units (x%.3f, asked x%.3f)\n", argv[a], group.c_str(),
                    bone_length(before, *mapping, c), bone_length(*motion, *mapping, c),
                    bone_length(*motion, *mapping, c) / bone_length(before, *mapping, c), factor);
      }
    }
    Result<std::string> text = io::write_bvh(*motion);
    if (!text.ok()) {
      std::fprintf(stderr, "%s: %s\n", argv[a], text.status().ToString().c_str());
      return 1;
    }
    const std::filesystem::path out = out_dir / std::filesystem::path(argv[a]).filename().replace_extension(".bvh");
    std::ofstream file(out, std::ios::binary);
    file << *text;
    if (!file.flush()) {
      std::fprintf(stderr, "%s: cannot write\n", out.c_str());
      return 1;
    }
  }
  return 0;
}

}  // namespace
}  // namespace mocapdb::bench

int main(int argc, char** argv) { return mocapdb::bench::run(argc, argv); }
