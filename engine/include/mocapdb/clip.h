// Clip metadata as the API returns it. Plain values; copy freely.
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <string_view>
#include <vector>

namespace mocapdb {

using ClipId = std::uint64_t;  // assigned by the database, never reused
inline constexpr std::uint32_t kUnknownTrimBegin = 0xFFFFFFFFu;  // ClipInfo::trim_begin

struct ClipInfo {
  ClipId id = 0;
  std::string name;      // file stem
  std::string source;    // path given at import
  std::string format;    // "bvh" | "asf/amc"
  double fps = 0;        // of the source file
  std::uint64_t frames = 0;
  std::uint32_t joints = 0;
  std::uint64_t checksum = 0;
  std::string convention;  // joint-name table that mapped it, "generic" (by structure) or "user"
  double height_m = 0;
  std::int64_t imported_unix = 0;
  std::map<std::string, std::string> tags;
  // The mapping made at import: for each of the 16 canonical joints (in
  // canonical_joint_name's order), the index into the stored motion's joints
  // (as export_bvh writes them: a BVH's in file order, an ASF's root then its
  // :hierarchy depth first) of the joint it was mapped from;
  // Database::mapped_joints gives their names. Empty for clips imported by
  // builds that did not store it.
  std::vector<std::uint32_t> joint_map;
  // Embedding state: 0 when no model exists yet.
  std::uint32_t model_version = 0;
  std::uint32_t embedded_frames = 0;
  float residual_mean = 0;  // out-of-sample extension residual (drift measure)
  // The first frame, at the model's frame rate, of the embedded range (idle
  // trimming drops the stretch before it): where a subsequence match's frames
  // start counting. kUnknownTrimBegin for embeddings written before it was
  // stored (any `build` rewrites them) and for clips without one.
  std::uint32_t trim_begin = kUnknownTrimBegin;
  // Set only when the clip was listed from its record alone (the search
  // state could not load) and its embedding record is there but cannot be
  // read: the embedding fields above are then unknown, not absent.
  std::string embedding_problem;
};

// The canonical skeleton's joints: "root", "chest", "neck", "head",
// "left_shoulder", "left_elbow", "left_wrist", "right_shoulder", ...,
// "left_hip", "left_knee", "left_ankle", "right_hip", ..., "right_ankle" (the
// names mapping files use). "" for i >= kCanonicalJoints.
inline constexpr std::size_t kCanonicalJoints = 16;
std::string_view canonical_joint_name(std::size_t i);

}  // namespace mocapdb
