// Seeded draws that are the same with every standard library. The output
// of std::mt19937_64 is fixed by the standard; std::shuffle and the
// std::*_distribution classes are not (libstdc++ and libc++ give another
// eval --sample, slack calibration or augmented clip for one seed).
// Thread-safety: none of its own; each caller owns its generator.
#pragma once

#include <cmath>
#include <cstdint>
#include <iterator>
#include <numbers>
#include <random>
#include <utility>

namespace mocapdb {

using SeededRng = std::mt19937_64;

// Uniform in [0, n) for n >= 1, without modulo bias: a draw at or above
// the largest multiple of n is drawn again (at most n in 2^64 are).
inline std::uint64_t uniform_below(SeededRng& rng, std::uint64_t n) {
  const std::uint64_t limit = UINT64_MAX - UINT64_MAX % n;
  for (;;) {
    const std::uint64_t x = rng();
    if (x < limit) return x % n;
  }
}

// Uniform in [0, 1): the top 53 bits of one draw.
inline double uniform_unit(SeededRng& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }

// Standard normal, by Box-Muller on two draws (log, sqrt and cos of the C
// library: equal up to its last-bit differences between platforms).
inline double standard_normal(SeededRng& rng) {
  const double u = 1.0 - uniform_unit(rng);  // (0, 1]: log(u) is finite
  const double v = uniform_unit(rng);
  return std::sqrt(-2.0 * std::log(u)) * std::cos(2.0 * std::numbers::pi * v);
}

// Fisher-Yates, from the back: the same permutation for the same seed everywhere.
template <typename RandomIt>
void seeded_shuffle(RandomIt first, RandomIt last, SeededRng& rng) {
  for (auto n = static_cast<std::uint64_t>(std::distance(first, last)); n > 1; --n) {
    using std::swap;
    swap(first[static_cast<std::ptrdiff_t>(n - 1)], first[static_cast<std::ptrdiff_t>(uniform_below(rng, n))]);
  }
}

}  // namespace mocapdb
