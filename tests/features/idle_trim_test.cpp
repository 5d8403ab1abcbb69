#include <doctest/doctest.h>

#include <vector>

#include "engine/features/features.h"
#include "engine/features/idle_trim.h"

using namespace mocapdb::features;

namespace {

// frames rows; frame t gets velocity energy energy[t] in one joint slot.
std::vector<float> clip_with_energy(const std::vector<float>& energy, int slot = kVelocityOffset + 10) {
  std::vector<float> rows(energy.size() * kFeatureDim, 0.25f);  // pose slots: irrelevant to the energy
  for (std::size_t t = 0; t < energy.size(); ++t) {
    for (int i = kVelocityOffset; i < kFeatureDim; ++i) rows[t * kFeatureDim + i] = 0;
    rows[t * kFeatureDim + slot] = energy[t];
  }
  return rows;
}

// 10 idle frames, 30 moving frames (energy 1), 20 idle frames.
std::vector<float> idle_motion_idle() {
  std::vector<float> e(60, 0.01f);
  for (int t = 10; t < 40; ++t) e[t] = 1.0f;
  return e;
}

}  // namespace

TEST_CASE("active_frames: idle ends are dropped, the margin kept on each side") {
  const auto rows = clip_with_energy(idle_motion_idle());
  IdleTrimOptions o;
  o.threshold = 0.5f;
  o.margin_seconds = 0.3;  // 3 frames at 10 fps
  FrameRange r = active_frames(rows.data(), 60, 10.0, o);
  CHECK(r.begin == 7);
  CHECK(r.end == 43);
  o.margin_seconds = 0;
  r = active_frames(rows.data(), 60, 10.0, o);
  CHECK(r.begin == 10);
  CHECK(r.end == 40);
  o.margin_seconds = 100;  // clamped to the clip
  r = active_frames(rows.data(), 60, 10.0, o);
  CHECK(r.begin == 0);
  CHECK(r.end == 60);
}

TEST_CASE("active_frames: off, no motion, or no frames keeps everything") {
  const auto rows = clip_with_energy(idle_motion_idle());
  IdleTrimOptions o;  // threshold 0: off
  FrameRange r = active_frames(rows.data(), 60, 10.0, o);
  CHECK(r.begin == 0);
  CHECK(r.end == 60);
  o.threshold = 0.5f;
  const auto still = clip_with_energy(std::vector<float>(20, 0.0f));
  r = active_frames(still.data(), 20, 10.0, o);
  CHECK(r.begin == 0);
  CHECK(r.end == 20);
  r = active_frames(nullptr, 0, 10.0, o);
  CHECK(r.size() == 0);
}

TEST_CASE("active_frames: never shorter than min_frames, widened about the centre inside the clip") {
  std::vector<float> e(40, 0.0f);
  for (int t = 18; t < 22; ++t) e[t] = 1.0f;  // p90 reference = 1 (4 of 40 frames)
  auto rows = clip_with_energy(e);
  IdleTrimOptions o;
  o.threshold = 0.5f;
  o.margin_seconds = 0;
  o.min_frames = 10;
  FrameRange r = active_frames(rows.data(), 40, 10.0, o);
  CHECK(r.size() == 10);
  CHECK(r.begin <= 18);
  CHECK(r.end >= 22);
  // Motion in the last frames: the widened range stays inside the clip.
  std::vector<float> late(40, 0.0f);
  for (int t = 36; t < 40; ++t) late[t] = 1.0f;
  rows = clip_with_energy(late);
  r = active_frames(rows.data(), 40, 10.0, o);
  CHECK(r.end == 40);
  CHECK(r.size() == 10);
  // A clip shorter than min_frames keeps all of its frames.
  rows = clip_with_energy({0, 1, 1, 0});
  r = active_frames(rows.data(), 4, 10.0, o);
  CHECK(r.begin == 0);
  CHECK(r.end == 4);
}

TEST_CASE("active_frames: the yaw-rate slot (radians/s) is not motion energy; root travel is") {
  std::vector<float> e(30, 0.0f);
  for (int t = 10; t < 20; ++t) e[t] = 1.0f;
  IdleTrimOptions o;
  o.threshold = 0.5f;
  o.margin_seconds = 0;
  // Joint motion in the middle, turning on the spot over the whole clip.
  auto rows = clip_with_energy(e);
  for (int t = 0; t < 30; ++t) rows[std::size_t(t) * kFeatureDim + kVelocityOffset + 1] = 5.0f;
  FrameRange r = active_frames(rows.data(), 30, 10.0, o);
  CHECK(r.begin == 10);
  CHECK(r.end == 20);
  // Forward root speed (slot 2 of the root velocity) counts.
  rows = clip_with_energy(e, kVelocityOffset + 2);
  r = active_frames(rows.data(), 30, 10.0, o);
  CHECK(r.begin == 10);
  CHECK(r.end == 20);
}

TEST_CASE("active_frames: the reference is the 90th percentile, so one spike does not set it") {
  std::vector<float> e(50, 0.01f);
  for (int t = 5; t < 45; ++t) e[t] = 1.0f;
  e[25] = 100.0f;  // a single glitch frame
  const auto rows = clip_with_energy(e);
  IdleTrimOptions o;
  o.threshold = 0.5f;
  o.margin_seconds = 0;
  const FrameRange r = active_frames(rows.data(), 50, 10.0, o);
  CHECK(r.begin == 5);
  CHECK(r.end == 45);
}
