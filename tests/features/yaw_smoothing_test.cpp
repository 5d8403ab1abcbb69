// Yaw-rate smoothing (features/yaw_smoothing.h): the blend formula, the
// window cut at the ends, and the other slots left alone.
#include <doctest/doctest.h>

#include <cmath>
#include <random>
#include <vector>

#include "engine/features/features.h"
#include "engine/features/yaw_smoothing.h"

namespace mocapdb::features {
namespace {

constexpr std::size_t kYaw = kVelocityOffset + 1;

std::vector<float> random_rows(std::uint32_t frames, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> g(0.f, 1.f);
  std::vector<float> rows(static_cast<std::size_t>(frames) * kFeatureDim);
  for (float& x : rows) x = g(rng);
  return rows;
}

TEST_CASE("yaw_half_window rounds seconds x fps; nothing to smooth without either") {
  CHECK(yaw_half_window(10, 1.0) == 10);
  CHECK(yaw_half_window(10, 0.84) == 8);
  CHECK(yaw_half_window(120, 0.5) == 60);
  CHECK(yaw_half_window(10, 0) == 0);
  CHECK(yaw_half_window(0, 1) == 0);
  CHECK(yaw_half_window(10, std::nan("")) == 0);
  CHECK(yaw_half_window(10, 0.04) == 0);
}

TEST_CASE("blend_yaw_rate: half the raw rate plus half its mean over the window cut at the ends; other slots untouched") {
  for (const std::uint32_t frames : {1u, 2u, 7u, 40u}) {
    for (const std::uint32_t h : {0u, 1u, 3u, 50u}) {
      CAPTURE(frames);
      CAPTURE(h);
      const std::vector<float> raw = random_rows(frames, frames * 31 + h);
      std::vector<float> rows = raw;
      blend_yaw_rate(rows.data(), frames, h);
      for (std::uint32_t t = 0; t < frames; ++t) {
        double sum = 0;
        int count = 0;
        for (long u = static_cast<long>(t) - h; u <= static_cast<long>(t) + h; ++u)
          if (u >= 0 && u < static_cast<long>(frames)) sum += raw[static_cast<std::size_t>(u) * kFeatureDim + kYaw], ++count;
        const double own = raw[static_cast<std::size_t>(t) * kFeatureDim + kYaw];
        const double want = h == 0 ? own : (1 - kYawBlend) * own + kYawBlend * sum / count;
        CHECK(rows[static_cast<std::size_t>(t) * kFeatureDim + kYaw] == doctest::Approx(want).epsilon(1e-6));
        for (int i = 0; i < kFeatureDim; ++i)
          if (static_cast<std::size_t>(i) != kYaw)
            CHECK(rows[static_cast<std::size_t>(t) * kFeatureDim + i] == raw[static_cast<std::size_t>(t) * kFeatureDim + i]);
      }
      std::vector<float> out(frames);
      blended_yaw_rates(raw.data(), frames, h, out.data());
      for (std::uint32_t t = 0; t < frames; ++t) CHECK(out[t] == rows[static_cast<std::size_t>(t) * kFeatureDim + kYaw]);
    }
  }
}

TEST_CASE("blend_yaw_rate keeps a steady turn and halves a step's swing around it") {
  constexpr std::uint32_t frames = 60, h = 10;
  std::vector<float> rows(static_cast<std::size_t>(frames) * kFeatureDim, 0.f);
  for (std::uint32_t t = 0; t < frames; ++t) rows[t * kFeatureDim + kYaw] = 0.3f + (t % 2 ? 1.f : -1.f);
  blend_yaw_rate(rows.data(), frames, h);
  for (std::uint32_t t = h; t + h < frames; ++t) {
    // The window's mean is the turn plus one unpaired swing over 21 frames.
    const double mean = 0.3 + (t % 2 ? 1.0 : -1.0) / 21.0;
    CHECK(rows[t * kFeatureDim + kYaw] == doctest::Approx(0.5 * (0.3 + (t % 2 ? 1 : -1)) + 0.5 * mean).epsilon(1e-5));
  }
}

}  // namespace
}  // namespace mocapdb::features
