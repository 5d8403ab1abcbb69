#include <doctest/doctest.h>

#include <cmath>
#include <random>

#include "engine/features/features.h"

using namespace mocapdb::features;

TEST_CASE("fit_feature_stats: per-dimension mean, one RMS scale per group, weights applied") {
  std::mt19937 rng(7);
  std::normal_distribution<float> noise(0, 1);
  const size_t n = 4000;
  std::vector<float> rows(n * kFeatureDim);
  for (size_t r = 0; r < n; ++r) {
    for (int i = 0; i < kFeatureDim; ++i) {
      const float group_scale = i < 48 ? 0.5f : i < 96 ? 3.0f : 10.0f;
      rows[r * kFeatureDim + i] = 5.0f + i * 0.1f + group_scale * (i % 2 ? 2.0f : 1.0f) * noise(rng);
    }
  }
  FeatureOptions options;
  options.angle_weight = 2;
  options.velocity_weight = 1;
  options.root_weight = 1;
  const FeatureStats stats = fit_feature_stats(rows.data(), n, options);
  CHECK(stats.mean[10] == doctest::Approx(6.0).epsilon(0.02));
  // One scale per group: the same inv_scale for every dimension of a group.
  CHECK(stats.inv_scale[0] == stats.inv_scale[47]);
  CHECK(stats.inv_scale[48] == stats.inv_scale[95]);
  // root_weight multiplies only the root's position and velocity slots.
  options.root_weight = 5;
  const FeatureStats rooted = fit_feature_stats(rows.data(), n, options);
  for (int i = 0; i < kFeatureDim; ++i) {
    const bool root_slot = i < 3 || (i >= 96 && i < 99);
    CHECK(rooted.inv_scale[i] == doctest::Approx(stats.inv_scale[i] * (root_slot ? 5.0f : 1.0f)));
  }
  standardize(stats, rows.data(), n);
  for (int g = 0; g < 3; ++g) {
    double sum_sq = 0, sum = 0;
    for (size_t r = 0; r < n; ++r) {
      for (int i = g * 48; i < (g + 1) * 48; ++i) sum_sq += double(rows[r * kFeatureDim + i]) * rows[r * kFeatureDim + i],
                                                   sum += rows[r * kFeatureDim + i];
    }
    const double rms = std::sqrt(sum_sq / (n * 48.0));
    CHECK(rms == doctest::Approx(g == 1 ? 2.0 : 1.0).epsilon(1e-3));
    CHECK(std::abs(sum / (n * 48.0)) < 1e-4);
  }
  // Within a group the 1:2 proportion between even and odd dimensions is kept.
  double even = 0, odd = 0;
  for (size_t r = 0; r < n; ++r) even += std::abs(rows[r * kFeatureDim + 100]), odd += std::abs(rows[r * kFeatureDim + 101]);
  CHECK(odd / even == doctest::Approx(2.0).epsilon(0.05));
}

TEST_CASE("fit_feature_stats with no rows or constant rows is finite") {
  FeatureOptions options;
  options.velocity_weight = 0.5f;
  options.root_weight = 1;
  const FeatureStats empty = fit_feature_stats(nullptr, 0, options);
  CHECK(empty.mean[0] == 0);
  CHECK(empty.inv_scale[120] == 0.5f);
  std::vector<float> constant(3 * kFeatureDim, 4.0f);
  const FeatureStats flat = fit_feature_stats(constant.data(), 3, options);
  CHECK(flat.inv_scale[0] == 1.0f);
  standardize(flat, constant.data(), 3);
  for (float v : constant) CHECK(v == 0.0f);
}

TEST_CASE("fit_feature_stats: per_dimension_scale blends the group scale with each dimension's own") {
  std::mt19937 rng(11);
  std::normal_distribution<float> noise(0, 1);
  const size_t n = 4000;
  std::vector<float> rows(n * kFeatureDim);
  // Within every group, odd dimensions spread 4x as much as even ones.
  for (size_t r = 0; r < n; ++r)
    for (int i = 0; i < kFeatureDim; ++i) rows[r * kFeatureDim + i] = (i % 2 ? 4.0f : 1.0f) * noise(rng);
  FeatureOptions options;
  options.position_weight = options.angle_weight = options.velocity_weight = 1;
  options.root_weight = 1;
  const FeatureStats group = fit_feature_stats(rows.data(), n, options);
  options.per_dimension_scale = 1;
  const FeatureStats own = fit_feature_stats(rows.data(), n, options);
  options.per_dimension_scale = 0.5f;
  const FeatureStats half = fit_feature_stats(rows.data(), n, options);
  for (int i : {10, 11, 60, 61, 120, 121}) {
    // 1: every dimension scaled by its own standard deviation (1 or 4).
    CHECK(own.inv_scale[i] == doctest::Approx(i % 2 ? 0.25 : 1.0).epsilon(0.03));
    // 0: the group's RMS std, sqrt((1 + 16) / 2), for both.
    CHECK(group.inv_scale[i] == doctest::Approx(1.0 / std::sqrt(8.5)).epsilon(0.03));
    // 0.5: the geometric mean of the two.
    CHECK(half.inv_scale[i] == doctest::Approx(std::sqrt(own.inv_scale[i] * group.inv_scale[i])).epsilon(1e-4));
  }
  // Weights still multiply (velocity slot 121, weight 3).
  options.per_dimension_scale = 1;
  options.velocity_weight = 3;
  CHECK(fit_feature_stats(rows.data(), n, options).inv_scale[121] == doctest::Approx(3 * own.inv_scale[121]));
}

TEST_CASE("fit_feature_stats: joint_weights multiply the joint's slots in all three groups") {
  std::mt19937 rng(3);
  std::normal_distribution<float> noise(0, 1);
  const size_t n = 500;
  std::vector<float> rows(n * kFeatureDim);
  for (auto& v : rows) v = noise(rng);
  FeatureOptions options;
  const FeatureStats plain = fit_feature_stats(rows.data(), n, options);
  options.joint_weights[6] = 3;    // left wrist
  options.joint_weights[0] = 0.5;  // root (its 9 slots, on top of root_weight)
  const FeatureStats weighted = fit_feature_stats(rows.data(), n, options);
  for (int i = 0; i < kFeatureDim; ++i) {
    const int joint = (i % 48) / 3;
    const float factor = joint == 6 ? 3.0f : joint == 0 ? 0.5f : 1.0f;
    CHECK(weighted.inv_scale[i] == doctest::Approx(plain.inv_scale[i] * factor));
    CHECK(weighted.mean[i] == plain.mean[i]);
  }
}
