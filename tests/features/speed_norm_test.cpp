#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "engine/features/features.h"
#include "engine/features/speed_norm.h"

using namespace mocapdb::features;

namespace {

// frames random rows (every slot in [-2, 2]).
std::vector<float> random_rows(std::uint32_t frames, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> u(-2.f, 2.f);
  std::vector<float> rows(static_cast<std::size_t>(frames) * kFeatureDim);
  for (float& v : rows) v = u(rng);
  return rows;
}

double pose_velocity_norm(const float* row) {
  double sum = 0;
  for (int i = kVelocityOffset + 3; i < kFeatureDim; ++i) sum += double{row[i]} * row[i];
  return std::sqrt(sum);
}

}  // namespace

TEST_CASE("speed_scale is the median pose-velocity norm (upper median), root slots left out") {
  // Frames whose pose-velocity norms are 1, 2, ..., 5 in one slot: median 3.
  // The root's velocity slots are huge and must not count.
  std::vector<float> rows(5 * kFeatureDim, 0.f);
  const int order[] = {4, 1, 5, 2, 3};
  for (int t = 0; t < 5; ++t) {
    rows[t * kFeatureDim + kVelocityOffset + 7] = static_cast<float>(order[t]);
    rows[t * kFeatureDim + kVelocityOffset + 0] = 100.f;
    rows[t * kFeatureDim + kVelocityOffset + 2] = -100.f;
  }
  CHECK(speed_scale(rows.data(), 5) == doctest::Approx(3.0));
  CHECK(speed_scale(rows.data(), 4) == doctest::Approx(4.0));  // frames 4 1 5 2: upper median of 1 2 4 5
  CHECK(speed_scale(rows.data(), 0) == 1.0);  // nothing to scale
  // A clip without pose motion, or with noise only, gets the floor 0.02.
  std::vector<float> still(6 * kFeatureDim, 0.5f);
  for (int t = 0; t < 6; ++t)
    for (int i = kVelocityOffset + 3; i < kFeatureDim; ++i) still[t * kFeatureDim + i] = 0.f;
  CHECK(speed_scale(still.data(), 6) == 0.02);
  for (int t = 0; t < 6; ++t) still[t * kFeatureDim + kVelocityOffset + 5] = 1e-4f;
  CHECK(speed_scale(still.data(), 6) == 0.02);
}

TEST_CASE("apply_speed_scale divides only the pose velocities; a clip twice as fast normalises to the same rows") {
  const std::uint32_t frames = 40;
  std::vector<float> slow = random_rows(frames, 3);
  std::vector<float> fast = slow;
  for (std::uint32_t t = 0; t < frames; ++t)
    for (int i = kVelocityOffset + 3; i < kFeatureDim; ++i) fast[t * kFeatureDim + i] *= 2.f;  // exact in binary
  const double s_slow = speed_scale(slow.data(), frames), s_fast = speed_scale(fast.data(), frames);
  CHECK(s_fast == 2 * s_slow);
  const std::vector<float> before = slow;
  apply_speed_scale(slow.data(), frames, s_slow);
  apply_speed_scale(fast.data(), frames, s_fast);
  CHECK(slow == fast);  // bit for bit
  std::vector<double> norms;
  for (std::uint32_t t = 0; t < frames; ++t) {
    const float* row = slow.data() + t * kFeatureDim;
    const float* old = before.data() + t * kFeatureDim;
    for (int i = 0; i < kVelocityOffset + 3; ++i) CHECK(row[i] == old[i]);  // positions, angles, root velocity
    for (int i = kVelocityOffset + 3; i < kFeatureDim; ++i) CHECK(row[i] == static_cast<float>(old[i] / s_slow));
    norms.push_back(pose_velocity_norm(row));
  }
  // After normalisation the median norm is 1.
  std::nth_element(norms.begin(), norms.begin() + frames / 2, norms.end());
  CHECK(norms[frames / 2] == doctest::Approx(1.0).epsilon(1e-5));
}
