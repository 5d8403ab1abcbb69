#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <vector>

#include "engine/core/portable_random.h"

using namespace mocapdb;

// Pinned draws: a seed gives these on every standard library (std::shuffle
// and std::normal_distribution gave others with libc++ than with libstdc++).
TEST_CASE("seeded draws are pinned for a seed") {
  SeededRng rng(7);
  std::vector<int> v(10);
  std::iota(v.begin(), v.end(), 0);
  seeded_shuffle(v.begin(), v.end(), rng);
  CHECK(v == std::vector<int>{0, 7, 4, 9, 3, 1, 2, 8, 6, 5});
  SeededRng again(7);
  CHECK(uniform_below(again, 1000) == 15);
  CHECK(uniform_unit(again) == doctest::Approx(0.94930120289264419).epsilon(1e-15));
  CHECK(standard_normal(again) == doctest::Approx(0.38890323470535709).epsilon(1e-12));
}

TEST_CASE("uniform_below covers [0, n) evenly; uniform_unit stays in [0, 1); standard_normal has mean 0, variance 1") {
  SeededRng rng(11);
  std::vector<int> counts(7, 0);
  for (int i = 0; i < 70000; ++i) ++counts[uniform_below(rng, 7)];
  for (int c : counts) CHECK(std::abs(c - 10000) < 400);  // ~4 standard deviations
  CHECK(uniform_below(rng, 1) == 0);
  CHECK(uniform_below(rng, UINT64_MAX) < UINT64_MAX);
  double lo = 1, hi = 0, sum = 0, sum_sq = 0;
  for (int i = 0; i < 100000; ++i) {
    const double u = uniform_unit(rng);
    lo = std::min(lo, u), hi = std::max(hi, u);
    const double z = standard_normal(rng);
    REQUIRE(std::isfinite(z));
    sum += z, sum_sq += z * z;
  }
  CHECK(lo >= 0);
  CHECK(hi < 1);
  CHECK(std::abs(sum / 1e5) < 0.02);
  CHECK(std::abs(sum_sq / 1e5 - 1) < 0.03);
}

TEST_CASE("seeded_shuffle is a permutation, every element reaches every place, and short ranges are fine") {
  SeededRng rng(3);
  std::vector<std::vector<int>> seen(5, std::vector<int>(5, 0));
  for (int t = 0; t < 5000; ++t) {
    std::vector<int> v{0, 1, 2, 3, 4};
    seeded_shuffle(v.begin(), v.end(), rng);
    std::vector<int> sorted = v;
    std::sort(sorted.begin(), sorted.end());
    REQUIRE(sorted == std::vector<int>{0, 1, 2, 3, 4});
    for (int p = 0; p < 5; ++p) ++seen[v[p]][p];
  }
  for (const auto& row : seen)
    for (int c : row) CHECK(std::abs(c - 1000) < 150);
  std::vector<int> empty, one{42};
  seeded_shuffle(empty.begin(), empty.end(), rng);
  seeded_shuffle(one.begin(), one.end(), rng);
  CHECK(one == std::vector<int>{42});
}
