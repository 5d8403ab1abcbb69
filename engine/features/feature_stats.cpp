#include <algorithm>
#include <cmath>

#include "engine/features/features.h"

namespace mocapdb::features {

FeatureStats fit_feature_stats(const float* rows, std::size_t n_rows, const FeatureOptions& options) {
  std::array<double, kFeatureDim> sum{}, sum_sq{};
  for (std::size_t r = 0; r < n_rows; ++r) {
    const float* row = rows + r * kFeatureDim;
    for (int i = 0; i < kFeatureDim; ++i) sum[i] += row[i];
  }
  FeatureStats stats;
  const double n = static_cast<double>(n_rows);
  for (int i = 0; i < kFeatureDim; ++i) stats.mean[i] = n_rows ? static_cast<float>(sum[i] / n) : 0.0f;
  // Second pass about the mean: numerically safer than E[x^2] - E[x]^2.
  for (std::size_t r = 0; r < n_rows; ++r) {
    const float* row = rows + r * kFeatureDim;
    for (int i = 0; i < kFeatureDim; ++i) {
      const double d = static_cast<double>(row[i]) - stats.mean[i];
      sum_sq[i] += d * d;
    }
  }
  const float weights[3] = {options.position_weight, options.angle_weight, options.velocity_weight};
  const double mix = std::clamp(static_cast<double>(options.per_dimension_scale), 0.0, 1.0);
  for (int g = 0; g < 3; ++g) {
    double variance = 0;
    for (int i = g * kGroupDim; i < (g + 1) * kGroupDim; ++i) variance += n_rows ? sum_sq[i] / n : 0.0;
    const double rms_std = std::sqrt(variance / kGroupDim);
    for (int i = g * kGroupDim; i < (g + 1) * kGroupDim; ++i) {
      const double own_std = n_rows ? std::sqrt(sum_sq[i] / n) : 0.0;
      const double scale = std::pow(rms_std, 1.0 - mix) * std::pow(own_std, mix);
      const double inv = scale > 1e-12 && std::isfinite(scale) ? weights[g] / scale : weights[g];
      stats.inv_scale[i] = static_cast<float>(inv);
    }
  }
  for (int offset : {kPositionOffset, kVelocityOffset}) {
    for (int i = offset; i < offset + 3; ++i) stats.inv_scale[i] *= options.root_weight;
  }
  for (int g = 0; g < 3; ++g) {
    for (int j = 0; j < skeleton::kCanonicalJointCount; ++j) {
      for (int c = 0; c < 3; ++c) stats.inv_scale[g * kGroupDim + j * 3 + c] *= options.joint_weights[j];
    }
  }
  return stats;
}

void standardize(const FeatureStats& stats, float* rows, std::size_t n_rows) {
  for (std::size_t r = 0; r < n_rows; ++r) {
    float* row = rows + r * kFeatureDim;
    for (int i = 0; i < kFeatureDim; ++i) row[i] = (row[i] - stats.mean[i]) * stats.inv_scale[i];
  }
}

}  // namespace mocapdb::features
