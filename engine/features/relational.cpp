#include "engine/features/relational.h"

#include <algorithm>
#include <cmath>

#include "engine/features/features.h"
#include "engine/skeleton/canonical.h"

namespace mocapdb::features {
namespace {

using J = skeleton::CanonicalJoint;

struct P {
  double x, y, z;
};

// Root-relative heading-frame position / H; the root itself is the origin
// (its position slots hold heights, not a position).
P position(const float* row, J j) {
  if (j == J::kRoot) return {0, 0, 0};
  const float* p = row + kPositionOffset + skeleton::index_of(j) * 3;
  return {p[0], p[1], p[2]};
}

// Unit direction of the bone from the canonical parent into j.
P bone(const float* row, J j) {
  const float* p = row + kAngleOffset + skeleton::index_of(j) * 3;
  return {p[0], p[1], p[2]};
}

double dist(P a, P b) { return std::sqrt((a.x - b.x) * (a.x - b.x) + (a.y - b.y) * (a.y - b.y) + (a.z - b.z) * (a.z - b.z)); }
double dot(P a, P b) { return a.x * b.x + a.y * b.y + a.z * b.z; }

}  // namespace

void relational_values(const float* row, float* out) {
  const P lw = position(row, J::kLeftWrist), rw = position(row, J::kRightWrist);
  const P la = position(row, J::kLeftAnkle), ra = position(row, J::kRightAnkle);
  const P head = position(row, J::kHead), chest = position(row, J::kChest);
  const P ls = position(row, J::kLeftShoulder), rs = position(row, J::kRightShoulder);
  const P lh = position(row, J::kLeftHip), rh = position(row, J::kRightHip);
  const double lower = std::min(la.y, ra.y);
  const double v[kRelationalDim] = {
      dist(lw, rw), dist(lw, head), dist(rw, head), dist(lw, rs), dist(rw, ls),
      dist(lw, lh), dist(rw, rh), dist(la, ra), dist(lw, la), dist(rw, ra),
      lw.y - head.y, rw.y - head.y, lw.y - ls.y, rw.y - rs.y, lw.y - lh.y, rw.y - rh.y, la.y - lower, ra.y - lower,
      lw.z - chest.z, rw.z - chest.z, lw.x - chest.x, chest.x - rw.x,
      dot(bone(row, J::kLeftElbow), bone(row, J::kLeftWrist)), dot(bone(row, J::kRightElbow), bone(row, J::kRightWrist)),
      dot(bone(row, J::kLeftKnee), bone(row, J::kLeftAnkle)), dot(bone(row, J::kRightKnee), bone(row, J::kRightAnkle)),
  };
  for (int i = 0; i < kRelationalDim; ++i) out[i] = static_cast<float>(v[i]);
}

void relational_rows(const float* rows, std::uint32_t frames, double fps, float* out) {
  for (std::uint32_t t = 0; t < frames; ++t)
    relational_values(rows + std::size_t{t} * kFeatureDim, out + std::size_t{t} * kRelationalRowDim);
  for (std::uint32_t t = 0; t < frames; ++t) {
    const std::uint32_t lo = t > 0 ? t - 1 : 0, hi = t + 1 < frames ? t + 1 : frames - 1;
    float* vel = out + std::size_t{t} * kRelationalRowDim + kRelationalDim;
    if (hi == lo) {
      std::fill(vel, vel + kRelationalDim, 0.0f);
      continue;
    }
    const double inv_span = fps / static_cast<double>(hi - lo);
    const float* a = out + std::size_t{lo} * kRelationalRowDim;
    const float* b = out + std::size_t{hi} * kRelationalRowDim;
    for (int i = 0; i < kRelationalDim; ++i) vel[i] = static_cast<float>((double{b[i]} - a[i]) * inv_span);
  }
}

}  // namespace mocapdb::features
