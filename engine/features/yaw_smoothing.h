// Yaw-rate smoothing: the root's yaw-rate slot (velocity group, slot
// kVelocityOffset + 1, radians per second) is mostly the pelvis swinging
// with every step; a turn is a slow drift under that swing, and a DTW on
// the raw rate sees a slow walk that turns as much like a straight walk as
// a brisk turn. The slot is replaced by
//
//   (1 - kYawBlend) * raw(t) + kYawBlend * mean of raw over [t - h, t + h]
//
// with h = yaw_half_window(fps, seconds) frames, the window cut at the
// clip's ends (the mean over the frames it covers). Half the swing stays
// (it separates gaits); the drift doubles its share. Measured
// (docs/DEFAULTS.md, Round 14), +-1 s: a database of one style queried
// with another, P@1 / P@10 0.908 / 0.904 -> 0.917 / 0.921 (normal queried)
// and 0.970 / 0.936 -> 0.970 / 0.942 the other way; leave-one-out mAP
// 0.826 -> 0.870.
//
// Thread-safety: pure functions.
#pragma once

#include <cstddef>
#include <cstdint>

namespace mocapdb::features {

inline constexpr double kYawBlend = 0.5;

// Frames on each side of the window: round(seconds * fps), 0 when either is
// not positive (no smoothing).
std::uint32_t yaw_half_window(double fps, double seconds);

// out[t] = the blended yaw rate of row t of `raw` (frames x kFeatureDim raw
// features, e.g. a clip's active range), t in [0, frames). half_window 0
// copies the raw slot. O(frames) (running sums in double).
void blended_yaw_rates(const float* raw, std::uint32_t frames, std::uint32_t half_window, float* out);

// Replaces the yaw-rate slot of every row of `raw` by blended_yaw_rates.
// No-op for half_window 0.
void blend_yaw_rate(float* raw, std::uint32_t frames, std::uint32_t half_window);

}  // namespace mocapdb::features
