// Motion augmentation: plausible new clips made from a real one, for the
// scaling benchmarks (`mocapdb bench augment`) and for tests that need more
// clips than the fixtures hold. Every variant keeps the source's skeleton and
// content; it differs in extent, tempo and posture, the way two takes of the
// same motion by one performer differ:
//   crop      a random window keeping `min_keep`..1 of the frames,
//   tempo     frame_time scaled by a factor in [1/max_tempo, max_tempo]
//             (the same poses played faster or slower),
//   posture   a constant offset per rotation channel, N(0, posture_deg),
//   tremor    smooth noise per rotation channel: N(0, tremor_deg) knots
//             every `tremor_period` frames, linearly interpolated.
// Root translation channels are left alone (a drift would be a new path, not a
// new take). Deterministic for a given seed.
//
// Thread-safety: pure function.
#pragma once

#include <cstdint>

#include "engine/io/motion.h"
#include "mocapdb/status.h"

namespace mocapdb::io {

struct AugmentOptions {
  double min_keep = 0.75;       // fraction of frames kept by the crop, (0, 1]
  double max_tempo = 1.2;       // >= 1
  double posture_deg = 3.0;     // >= 0
  double tremor_deg = 1.0;      // >= 0
  std::uint32_t tremor_period = 30;  // frames between noise knots, >= 1
};

// A variant of `source`. Errors: InvalidArgument for options out of range or
// a motion without frames.
Result<Motion> augment_motion(const Motion& source, const AugmentOptions& options, std::uint64_t seed);

}  // namespace mocapdb::io
