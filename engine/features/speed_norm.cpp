#include "engine/features/speed_norm.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "engine/features/features.h"

namespace mocapdb::features {

namespace {
constexpr int kFirstPoseVelocity = kVelocityOffset + 3;  // after the root's three slots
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
  return *mid > 1e-6 ? *mid : 1.0;
}

void apply_speed_scale(float* raw, std::size_t rows, double scale) {
  for (std::size_t t = 0; t < rows; ++t) {
    float* row = raw + t * kFeatureDim;
    for (int i = kFirstPoseVelocity; i < kFeatureDim; ++i) row[i] = static_cast<float>(row[i] / scale);
  }
}

}  // namespace mocapdb::features
