// Idle trimming: the frame range of a clip that holds its motion, without
// the stretches at either end where the actor stands still (takes of one
// motion differ in how long they wait before and after it).
//
// Motion energy of frame t = the Euclidean norm of its raw (not
// standardised) velocity group without the yaw-rate slot: the 15 joints'
// pose velocities and the root's lateral / forward speed, heights per
// second. A frame is active when its energy is >= threshold x the clip's
// reference energy (the 90th percentile of its frames' energies: a peak that
// one noisy frame cannot set). The range runs from the first to the last
// active frame, widened by margin_seconds on each side (clamped to the clip).
// It is never shorter than min(frames, min_frames): a shorter range is
// widened about its centre. threshold <= 0 (or a clip without motion) keeps
// every frame.
//
// Thread-safety: pure function.
#pragma once

#include <cstdint>

namespace mocapdb::features {

struct IdleTrimOptions {
  float threshold = 0;          // fraction of the reference energy; 0 = off
  double margin_seconds = 0.3;  // kept on each side of the active frames
  std::uint32_t min_frames = 8;
};

struct FrameRange {
  std::uint32_t begin = 0, end = 0;  // [begin, end)
  std::uint32_t size() const { return end - begin; }
};

// raw: frames x kFeatureDim RAW features at `fps` (compute_features output).
// REQUIRES: fps > 0; raw holds frames rows (frames may be 0: {0, 0}).
FrameRange active_frames(const float* raw, std::uint32_t frames, double fps, const IdleTrimOptions& options);

}  // namespace mocapdb::features
