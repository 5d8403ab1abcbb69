// bench_skeleton_variants: motion files rewritten as if captured on another
// skeleton — other joint placement and body proportions, the same motion —
// for bench/holdout_skeletons.sh, which queries a database with them.
//
//   bench_skeleton_variants OUT_DIR [GROUP=FACTOR]... [--] FILE...
//
// GROUP names canonical joints. For each, every link of the source skeleton
// from the joint's canonical parent down to it (for the root: from the file
// root down to it) has its local translation t (the offset, with the axes
// that have position channels taken from every frame's channel values)
// multiplied by FACTOR. The canonical bone (parent joint -> joint) is then
// exactly FACTOR times as long in every frame, whatever intermediate joints
// the convention has (Bandai: chest -> Shoulder_L -> UpperArm_L):
//   shoulder  left/right shoulder sockets from the chest (shoulder width),
//   hip       left/right hip joints from the root (pelvis width, hip height),
//   spine     chest from the root,
//   arm       elbows and wrists (upper arm and forearm),
//   leg       knees and ankles (thigh and shin),
//   root      the root from the file root (the body's height above the floor
//             and its path; with `leg`, the feet stay near the floor, within
//             the hip's own height difference).
// and one shift:
//   hipdrop=D moves both hip joints D file units down the pelvis (along the
//             root -> chest direction at frame 0, held fixed in the root's
//             frame) and shortens each thigh by D, as a convention that
//             places the hip centres lower fits the same body (CMU's sit
//             ~8 cm below Bandai's): a leg straight down the pelvis keeps
//             its knee and foot where they were; D may be negative.
// Every rotation is kept, so the poses are the same; only where the joints
// sit changes. A group given twice is refused.
//
// Output: OUT_DIR/<stem>.bvh (BVH whatever the input format); an existing
// output file is never overwritten (two inputs of one stem, or BVH inputs
// in OUT_DIR itself, are errors), so no input is replaced. OUT_DIR is the
// caller's choice and is not checked: for Bandai files (read from
// ../shared/data) it must be outside the repository, whose licence rule
// forbids derivatives in it (bench/holdout_skeletons.sh writes below its
// WORK_DIR).
// Self-check: every rewritten clip's canonical bones of the scaled groups
// are measured at frame 0 by forward kinematics; a ratio off its FACTOR by
// more than 1e-6 relative is an error. The first file's lengths are printed.
#include <array>
#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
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
      {"leg", {CanonicalJoint::kLeftKnee, CanonicalJoint::kLeftAnkle, CanonicalJoint::kRightKnee,
               CanonicalJoint::kRightAnkle}},
      {"root", {CanonicalJoint::kRoot}},
  };
  return kGroups;
}

int fail(const std::string& message) {
  std::fprintf(stderr, "bench_skeleton_variants: %s\n", message.c_str());
  return 1;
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

// The source joints whose translations make up canonical joint c's bone:
// from c's joint up to (not including) its canonical parent's joint, or up to
// and including the file root for the canonical root.
std::vector<std::int32_t> bone_links(const io::Motion& motion, const skeleton::JointMapping& mapping,
                                     CanonicalJoint c) {
  const std::int32_t top = c == CanonicalJoint::kRoot
                               ? -1
                               : mapping.joint_index[skeleton::index_of(skeleton::canonical_parent(c))];
  std::vector<std::int32_t> links;
  for (std::int32_t j = mapping.joint_index[skeleton::index_of(c)]; j != top && j >= 0; j = motion.joints[j].parent) {
    links.push_back(j);
  }
  return links;
}

double bone_length(const io::Motion& motion, const skeleton::JointMapping& mapping, CanonicalJoint c);

// Adds `delta` (a vector in the joint's parent frame) to joint j's local
// translation in every frame, as scale_translation scales it.
void shift_translation(io::Motion& motion, std::int32_t j, const double* delta) {
  io::JointDef& joint = motion.joints[j];
  bool channel_axis[3] = {false, false, false};
  for (std::size_t c = 0; c < joint.channels.size(); ++c) {
    const int axis = static_cast<int>(joint.channels[c]);
    if (axis > 2) continue;
    channel_axis[axis] = true;
    for (std::uint64_t f = 0; f < motion.frame_count; ++f) {
      motion.values[f * motion.channel_count + joint.channel_begin + c] += delta[axis];
    }
  }
  for (int axis = 0; axis < 3; ++axis) {
    if (!channel_axis[axis]) joint.offset[axis] += delta[axis];
  }
}

struct Frame0 {
  std::vector<double> positions, rotations;  // joints x 3, joints x 9 (row-major)
};
Frame0 frame0(const io::Motion& motion) {
  Frame0 f{std::vector<double>(motion.joints.size() * 3), std::vector<double>(motion.joints.size() * 9)};
  skeleton::forward_kinematics(motion, 0, f.positions.data(), f.rotations.data());
  return f;
}

// The unit root -> chest direction at frame 0 (world).
std::array<double, 3> pelvis_up(const io::Motion& motion, const skeleton::JointMapping& mapping) {
  const Frame0 f = frame0(motion);
  const std::int32_t r = mapping.joint_index[skeleton::index_of(CanonicalJoint::kRoot)];
  const std::int32_t c = mapping.joint_index[skeleton::index_of(CanonicalJoint::kChest)];
  std::array<double, 3> up{};
  double norm = 0;
  for (int k = 0; k < 3; ++k) {
    up[k] = f.positions[c * 3 + k] - f.positions[r * 3 + k];
    norm += up[k] * up[k];
  }
  for (double& v : up) v /= std::sqrt(norm);
  return up;
}

// Moves the hip joints `drop` file units along -pelvis_up (see hipdrop).
// Returns the hips' measured displacement along pelvis_up at frame 0, each.
std::array<double, 2> drop_hips(io::Motion& motion, const skeleton::JointMapping& mapping, double drop) {
  const std::array<double, 3> up = pelvis_up(motion, mapping);
  const Frame0 before = frame0(motion);
  const CanonicalJoint hips[2] = {CanonicalJoint::kLeftHip, CanonicalJoint::kRightHip};
  for (CanonicalJoint h : hips) {
    const std::vector<std::int32_t> links = bone_links(motion, mapping, h);
    const std::int32_t link = links.back();  // the one whose parent is the root's joint
    const std::int32_t parent = motion.joints[link].parent;
    const double* g = &before.rotations[parent * 9];  // parent frame -> world
    double delta[3];
    for (int i = 0; i < 3; ++i) delta[i] = -drop * (g[0 * 3 + i] * up[0] + g[1 * 3 + i] * up[1] + g[2 * 3 + i] * up[2]);
    shift_translation(motion, link, delta);
    const CanonicalJoint knee = h == CanonicalJoint::kLeftHip ? CanonicalJoint::kLeftKnee : CanonicalJoint::kRightKnee;
    const double thigh = bone_length(motion, mapping, knee);  // unchanged by the hip's shift
    if (!(thigh > drop)) return {std::nan(""), std::nan("")};
    for (std::int32_t l : bone_links(motion, mapping, knee)) scale_translation(motion, l, (thigh - drop) / thigh);
  }
  const Frame0 after = frame0(motion);
  std::array<double, 2> moved{};
  for (int i = 0; i < 2; ++i) {
    const std::int32_t j = mapping.joint_index[skeleton::index_of(hips[i])];
    for (int k = 0; k < 3; ++k) moved[i] += (after.positions[j * 3 + k] - before.positions[j * 3 + k]) * up[k];
  }
  return moved;
}

// Length at frame 0 of canonical joint c's bone (for the root: from the file
// root's origin, i.e. its world position).
double bone_length(const io::Motion& motion, const skeleton::JointMapping& mapping, CanonicalJoint c) {
  std::vector<double> positions(motion.joints.size() * 3);
  skeleton::forward_kinematics(motion, 0, positions.data(), nullptr);
  const std::int32_t a = mapping.joint_index[skeleton::index_of(c)];
  double sum = 0;
  for (int k = 0; k < 3; ++k) {
    const double from = c == CanonicalJoint::kRoot
                            ? 0.0
                            : positions[mapping.joint_index[skeleton::index_of(skeleton::canonical_parent(c))] * 3 + k];
    sum += std::pow(positions[a * 3 + k] - from, 2);
  }
  return std::sqrt(sum);
}

int run(int argc, char** argv) {
  const char* usage = "usage: bench_skeleton_variants OUT_DIR [GROUP=FACTOR]... [--] FILE...";
  if (argc < 3) {
    std::fprintf(stderr, "%s\n", usage);
    return 2;
  }
  const std::filesystem::path out_dir = argv[1];
  std::map<std::string, double> factors;
  double hip_drop = 0;
  bool has_hip_drop = false;
  int first_file = 2;
  for (; first_file < argc; ++first_file) {
    const std::string arg = argv[first_file];
    if (arg == "--") {
      ++first_file;
      break;
    }
    const auto eq = arg.find('=');
    if (eq == std::string::npos) break;
    const std::string group = arg.substr(0, eq);
    char* end = nullptr;
    if (group == "hipdrop") {
      hip_drop = std::strtod(arg.c_str() + eq + 1, &end);
      if (*end != '\0' || end == arg.c_str() + eq + 1 || !std::isfinite(hip_drop) || has_hip_drop) {
        std::fprintf(stderr, "bench_skeleton_variants: bad or repeated \"%s\" (hipdrop=LENGTH in file units)\n",
                     arg.c_str());
        return 2;
      }
      has_hip_drop = true;
      continue;
    }
    const double factor = std::strtod(arg.c_str() + eq + 1, &end);
    if (!groups().count(group) || *end != '\0' || !(factor > 0) || !std::isfinite(factor)) {
      std::fprintf(stderr,
                   "bench_skeleton_variants: bad variant \"%s\": GROUP=FACTOR, GROUP one of shoulder hip spine arm "
                   "leg root, FACTOR > 0 (a file name with '=' goes after --)\n",
                   arg.c_str());
      return 2;
    }
    if (!factors.emplace(group, factor).second) {
      std::fprintf(stderr, "bench_skeleton_variants: group \"%s\" given twice\n", group.c_str());
      return 2;
    }
  }
  if (first_file >= argc) {
    std::fprintf(stderr, "%s\n(no FILE given)\n", usage);
    return 2;
  }
  std::error_code ec;
  std::filesystem::create_directories(out_dir, ec);
  if (ec) return fail(out_dir.string() + ": " + ec.message());
  for (int a = first_file; a < argc; ++a) {
    Result<io::Motion> motion = io::read_motion_file(argv[a]);
    if (!motion.ok()) return fail(motion.status().ToString());
    Result<skeleton::JointMapping> mapping = skeleton::map_to_canonical(*motion, argv[a]);
    if (!mapping.ok()) return fail(mapping.status().ToString());
    std::map<CanonicalJoint, double> length_before;
    for (const auto& [group, factor] : factors) {
      for (CanonicalJoint c : groups().at(group)) length_before[c] = bone_length(*motion, *mapping, c);
    }
    for (const auto& [group, factor] : factors) {
      for (CanonicalJoint c : groups().at(group)) {
        for (std::int32_t link : bone_links(*motion, *mapping, c)) scale_translation(*motion, link, factor);
      }
    }
    for (const auto& [group, factor] : factors) {
      for (CanonicalJoint c : groups().at(group)) {
        const double before = length_before[c], after = bone_length(*motion, *mapping, c);
        if (std::abs(after - factor * before) > 1e-6 * factor * before + 1e-12) {
          return fail(std::string(argv[a]) + ": " + group + " bone " + std::string(skeleton::canonical_name(c)) +
                      " " + std::to_string(before) + " -> " + std::to_string(after) + ", asked x" +
                      std::to_string(factor));
        }
        if (a == first_file) {
          std::printf("%s: %s bone %s %.4f -> %.4f file units (x%.4f)\n", argv[a], group.c_str(),
                      std::string(skeleton::canonical_name(c)).c_str(), before, after, after / before);
        }
      }
    }
    if (has_hip_drop) {
      const std::array<double, 2> moved = drop_hips(*motion, *mapping, hip_drop);
      for (double m : moved) {
        if (!(std::abs(m + hip_drop) <= 1e-6 * (std::abs(hip_drop) + 1))) {  // also a thigh not longer than D
          return fail(std::string(argv[a]) + ": hipdrop moved a hip " + std::to_string(-m) + " down, asked " +
                      std::to_string(hip_drop));
        }
      }
      if (a == first_file) {
        std::printf("%s: hipdrop hips %.4f / %.4f file units down the pelvis\n", argv[a], -moved[0], -moved[1]);
      }
    }
    Result<std::string> text = io::write_bvh(*motion);
    if (!text.ok()) return fail(std::string(argv[a]) + ": " + text.status().ToString());
    const std::filesystem::path out = out_dir / std::filesystem::path(argv[a]).filename().replace_extension(".bvh");
    if (std::filesystem::exists(out)) return fail(out.string() + ": exists (never overwritten)");
    errno = 0;
    std::ofstream file(out, std::ios::binary);
    file << *text;
    file.close();
    if (!file) return fail(out.string() + ": cannot write: " + std::strerror(errno));
  }
  return 0;
}

}  // namespace
}  // namespace mocapdb::bench

int main(int argc, char** argv) { return mocapdb::bench::run(argc, argv); }
