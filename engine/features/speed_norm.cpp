#include "engine/features/speed_norm.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "engine/features/features.h"

namespace mocapdb::features {

namespace {
constexpr int kFirstPoseVelocity = kVelocityOffset + 3;  // after the root's three slots
// Heights per second, summed over 15 joints: below any real motion (the dev
// clips' medians are far above it).
constexpr double kMinSpeedScale = 0.02;
}  // namespace

double speed_scale(const float* raw, std::uint32_t frames) {
  if (frames == 0) return 1.0;
  std::vector<double> norms(frames);
  for (std::uint32_t t = 0; t < frames; ++t) {
    const float* row = raw + static_cast<std::size_t>(t) * kFeatureDim;
    double sum = 0;
    for (int i = kFirstPoseVelocity; i < kFeatureDim; ++i) sum += static_cast<double>(row[i]) * row[i];
    norms[t] = std::sqrt(sum);
  }
  const auto mid = norms.begin() + static_cast<std::ptrdiff_t>(frames / 2);
  std::nth_element(norms.begin(), mid, norms.end());
  // A floor, not just a guard: a nearly still clip (a held pose, capture
  // noise) would otherwise have its noise scaled up to a moving clip's.
  return std::max(*mid, kMinSpeedScale);
}

void apply_speed_scale(float* raw, std::size_t rows, double scale) {
  for (std::size_t t = 0; t < rows; ++t) {
    float* row = raw + t * kFeatureDim;
    for (int i = kFirstPoseVelocity; i < kFeatureDim; ++i) row[i] = static_cast<float>(row[i] / scale);
  }
}

}  // namespace mocapdb::features
