// The canonical 16-joint skeleton every input skeleton is mapped onto
// (METHOD.md §1), and user-supplied mapping files for skeletons the built-in
// rules (name tables, structural fallback) do not map as wanted.
//
// Thread-safety: everything here is a pure function or a plain value.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>

#include "mocapdb/status.h"

namespace mocapdb::skeleton {

// Order is part of the feature layout and of stored mappings: never reorder.
enum class CanonicalJoint : std::uint8_t {
  kRoot, kChest, kNeck, kHead,
  kLeftShoulder, kLeftElbow, kLeftWrist,
  kRightShoulder, kRightElbow, kRightWrist,
  kLeftHip, kLeftKnee, kLeftAnkle,
  kRightHip, kRightKnee, kRightAnkle
};
constexpr int kCanonicalJointCount = 16;

constexpr int index_of(CanonicalJoint j) { return static_cast<int>(j); }
constexpr CanonicalJoint joint_at(int i) { return static_cast<CanonicalJoint>(i); }

// "root", "chest", "neck", "head", "left_shoulder", "left_elbow", "left_wrist",
// "right_shoulder", ..., "right_ankle". The names used in mapping files.
std::string_view canonical_name(CanonicalJoint joint);
// Inverse of canonical_name; nullopt for an unknown name.
std::optional<CanonicalJoint> canonical_from_name(std::string_view name);

// The canonical parent (the joint the bone into `joint` starts from): root has
// none and returns itself; chest->root, neck->chest, head->neck,
// shoulders->chest, elbow->shoulder, wrist->elbow, hips->root, knee->hip,
// ankle->knee.
CanonicalJoint canonical_parent(CanonicalJoint joint);

// The joint on the other side of the body (left_elbow <-> right_elbow);
// the midline joints map to themselves.
CanonicalJoint mirror_joint(CanonicalJoint joint);

// A user mapping: the source joint name playing each canonical role, indexed
// by CanonicalJoint. Every entry is non-empty after a successful parse.
struct UserMapping {
  std::array<std::string, kCanonicalJointCount> source_names;
};

// Parses a JSON object {"root": "pelvis", "left_shoulder": "upperarm_l", ...}
// with exactly the 16 canonical names as keys and non-empty strings as values.
// Errors (InvalidArgument) are prefixed with `source_name` and name the key:
// not JSON / not an object, unknown key, a key given twice, non-string or empty
// value, missing keys (all listed), one source joint used for two roles.
Result<UserMapping> parse_mapping_json(std::string_view text, std::string_view source_name);

// Reads and parses a mapping file. NotFound / IOError when it cannot be read;
// files above 1 MiB are refused (InvalidArgument) rather than read.
Result<UserMapping> load_mapping_file(const std::filesystem::path& path);

}  // namespace mocapdb::skeleton
