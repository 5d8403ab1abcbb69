// Deterministic training-frame sampling for Isomap (METHOD.md §2: train on a
// sample of frames drawn across the database, not on the first n frames).
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "mocapdb/status.h"

namespace mocapdb::embed {

struct FrameRef {
  uint32_t clip;   // index into frames_per_clip
  uint32_t frame;  // frame index inside that clip
  friend bool operator==(const FrameRef&, const FrameRef&) = default;
};

// Stratified sample of exactly n distinct frames: clip i receives its
// largest-remainder share of n * frames_i / total frames (ties to the lower
// clip index), and a clip with q samples contributes one frame from each of q
// equal time strata, placed inside its stratum by a jitter drawn from `seed`.
// The result is sorted by (clip, frame) and depends only on the arguments
// (same on every platform).
// Errors: InvalidArgument when n == 0 or n exceeds the total frame count.
Result<std::vector<FrameRef>> sample_frames(std::span<const uint32_t> frames_per_clip, size_t n,
                                            uint64_t seed);

}  // namespace mocapdb::embed
