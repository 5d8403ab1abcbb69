#include "engine/features/idle_trim.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "engine/features/features.h"

namespace mocapdb::features {
namespace {

constexpr int kYawRateSlot = kVelocityOffset + 1;

double motion_energy(const float* row) {
  double sum = 0;
  for (int i = kVelocityOffset; i < kVelocityOffset + kGroupDim; ++i) {
    if (i == kYawRateSlot) continue;
    sum += static_cast<double>(row[i]) * row[i];
  }
  return std::sqrt(sum);
}

}  // namespace

FrameRange active_frames(const float* raw, std::uint32_t frames, double fps, const IdleTrimOptions& options) {
  const FrameRange all{0, frames};
  if (!(options.threshold > 0) || frames == 0) return all;
  std::vector<double> energy(frames);
  for (std::uint32_t t = 0; t < frames; ++t) energy[t] = motion_energy(raw + std::size_t{t} * kFeatureDim);
  std::vector<double> sorted = energy;
  const std::size_t p90 = std::min<std::size_t>(frames - 1, static_cast<std::size_t>(0.9 * frames));
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(p90), sorted.end());
  const double cut = options.threshold * sorted[p90];
  if (!(cut > 0) || !std::isfinite(cut)) return all;
  std::uint32_t first = 0, last = frames - 1;
  while (first < frames && energy[first] < cut) ++first;
  while (last > first && energy[last] < cut) --last;
  if (first == frames) return all;
  const double margin_frames = std::max(0.0, options.margin_seconds) * fps;
  const auto margin = static_cast<std::uint32_t>(std::min<double>(std::llround(margin_frames), frames));
  FrameRange r{first > margin ? first - margin : 0, std::min<std::uint32_t>(frames, last + 1 + margin)};
  const std::uint32_t want = std::min(frames, options.min_frames);
  if (r.size() < want) {
    const std::uint32_t centre = r.begin + r.size() / 2;
    r.begin = centre > want / 2 ? centre - want / 2 : 0;
    r.begin = std::min(r.begin, frames - want);
    r.end = r.begin + want;
  }
  return r;
}

}  // namespace mocapdb::features
