// ReaderLimits: the stated bounds every reader checks before it allocates, so
// that a number in a hostile file cannot drive a huge allocation. A file that
// exceeds a limit is rejected with InvalidArgument("<file>:<line>: ..."),
// one over max_file_bytes with InvalidArgument("<file>: larger than ...").
#pragma once

#include <cstdint>

namespace mocapdb::io {

struct ReaderLimits {
  // A file's bytes, checked before it is read into memory (and again while
  // it is read, should it grow): a 60-channel BVH at 120 fps reaches 2 GiB
  // after about 9 hours; a larger "motion file" is a wrong path or hostile.
  std::uint64_t max_file_bytes = std::uint64_t{1} << 31;
  std::uint32_t max_joints = 1024;          // joints (BVH) / bones + root (ASF)
  std::uint32_t max_depth = 128;            // nesting depth of the hierarchy
  std::uint64_t max_frames = 10'000'000;    // frames in one clip
  std::uint64_t max_values = 400'000'000;   // frames x channels (8 bytes each)
  // A BVH's Frame Time, seconds: 10 kHz to one frame a minute (beyond
  // either, a clip's length or rate is a typo or hostile, and resampling
  // it would not end sensibly).
  double min_frame_time = 1e-4;
  double max_frame_time = 60;
  // Every number of a file (offsets, lengths, channel values): no capture
  // comes near 1e9 in any unit (a billion millimetres or degrees); a larger
  // one is damage, and it would overflow forward kinematics into
  // non-finite positions far from the line that caused them.
  double max_abs_value = 1e9;
  // ASF `:units length` (0.45 in CMU's files; metres per unit = 0.0254 /
  // it): one below this is a typo or damage (1e-6 already makes a unit of
  // 25 km).
  double min_length_unit = 1e-6;
};

}  // namespace mocapdb::io
