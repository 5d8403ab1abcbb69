// Motion: a skeleton hierarchy plus per-frame channel values, exactly as read
// from a file (BVH or ASF/AMC). No unit conversion, no resampling: that is
// skeleton/'s job. This is the reader's output and the clip store's lossless
// record of the original motion.
//
// Forward-kinematics contract (skeleton/ implements it, readers must produce
// data that obeys it):
//   local rotation  L_j = C_j * R_j,1 * R_j,2 * ... * C_j^T
//                   where R_j,i is the elementary rotation of the i-th rotation
//                   channel of joint j in file order (angles in degrees) and
//                   C_j is `pre_rotation` (identity for BVH; the ASF bone axis).
//   local translation t_j = offset_j, with each axis that has a position
//                   channel replaced by that channel's value (BVH files with
//                   6 channels per joint, e.g. Bandai, store the offset there).
//   global          G_j = G_parent * L_j,  P_j = P_parent + G_parent * t_j.
// Joints are stored parents-first (parent index < own index; root is 0).
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace mocapdb::io {

enum class Channel : std::uint8_t { kXposition, kYposition, kZposition, kXrotation, kYrotation, kZrotation };
enum class SourceFormat : std::uint8_t { kBvh, kAsfAmc };

struct JointDef {
  std::string name;
  std::int32_t parent = -1;                  // index into Motion::joints, -1 for the root
  std::array<double, 3> offset{0, 0, 0};     // file units, in the parent's rest frame
  std::array<double, 9> pre_rotation{1, 0, 0, 0, 1, 0, 0, 0, 1};  // row-major C_j
  std::vector<Channel> channels;             // file order
  std::uint32_t channel_begin = 0;           // column of this joint's first channel in a frame row
  bool has_end_site = false;
  std::array<double, 3> end_site{0, 0, 0};   // offset of the End Site (BVH) / bone tip (ASF)
};

struct Motion {
  SourceFormat format = SourceFormat::kBvh;
  std::vector<JointDef> joints;
  std::uint32_t channel_count = 0;   // columns per frame row
  std::uint64_t frame_count = 0;
  double frame_time = 0;             // seconds per frame (> 0)
  // Metres per file length unit as far as the file says (ASF `length` unit is
  // inverse-scaled; BVH says nothing, so 0 = unknown and skeleton/ infers it
  // from the skeleton height).
  double metres_per_unit = 0;
  std::vector<double> values;        // frame-major: frame_count x channel_count

  double fps() const { return frame_time > 0 ? 1.0 / frame_time : 0; }
  const double* frame(std::uint64_t f) const { return values.data() + f * channel_count; }
};

}  // namespace mocapdb::io
