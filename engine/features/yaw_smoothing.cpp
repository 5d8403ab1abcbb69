#include "engine/features/yaw_smoothing.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "engine/features/features.h"

namespace mocapdb::features {

namespace {
constexpr std::size_t kYawSlot = kVelocityOffset + 1;
}  // namespace

std::uint32_t yaw_half_window(double fps, double seconds) {
  if (!(fps > 0) || !(seconds > 0)) return 0;
  const double frames = std::round(seconds * fps);
  return frames >= 1e6 ? 1000000u : static_cast<std::uint32_t>(frames);
}

void blended_yaw_rates(const float* raw, std::uint32_t frames, std::uint32_t half_window, float* out) {
  // prefix[t] = sum of the raw slot over rows [0, t).
  std::vector<double> prefix(static_cast<std::size_t>(frames) + 1, 0.0);
  for (std::uint32_t t = 0; t < frames; ++t)
    prefix[t + 1] = prefix[t] + static_cast<double>(raw[static_cast<std::size_t>(t) * kFeatureDim + kYawSlot]);
  for (std::uint32_t t = 0; t < frames; ++t) {
    const double value = raw[static_cast<std::size_t>(t) * kFeatureDim + kYawSlot];
    if (half_window == 0) {
      out[t] = static_cast<float>(value);
      continue;
    }
    const std::uint32_t lo = t > half_window ? t - half_window : 0;
    const std::uint32_t hi = static_cast<std::uint32_t>(std::min<std::uint64_t>(std::uint64_t{t} + half_window + 1, frames));
    const double mean = (prefix[hi] - prefix[lo]) / static_cast<double>(hi - lo);
    out[t] = static_cast<float>((1 - kYawBlend) * value + kYawBlend * mean);
  }
}

void blend_yaw_rate(float* raw, std::uint32_t frames, std::uint32_t half_window) {
  if (half_window == 0 || frames == 0) return;
  std::vector<float> yaw(frames);
  blended_yaw_rates(raw, frames, half_window, yaw.data());
  for (std::uint32_t t = 0; t < frames; ++t) raw[static_cast<std::size_t>(t) * kFeatureDim + kYawSlot] = yaw[t];
}

}  // namespace mocapdb::features
