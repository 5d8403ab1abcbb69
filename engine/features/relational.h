// Relational pose features: the pose described by relations between body
// parts rather than by coordinates (the idea of Müller et al.'s relational
// motion features, here in continuous form): distances between end effectors
// and body landmarks, signed heights of the hands against head / shoulder /
// hip and of each foot above the lower one, forward / outward offsets of the
// hands from the chest, elbow and knee flexion. Such relations ("hand above
// the head", "hands apart") tend to hold whatever the performer's style.
//
// Computed from the RAW stored feature rows (features.h layout: root-relative
// heading-frame positions divided by body height, unit bone directions), so
// no new stored data is needed.
//
// Layout of one relational row (kRelationalRowDim floats): the
// kRelationalDim values, then their time derivatives (per second, central
// differences, one-sided at the ends, zeros for a 1-frame clip). Values, in
// subset order (RelationalSubset gives each subset's [begin, end)):
//   distances  0 |lw - rw|  1 |lw - head|  2 |rw - head|  3 |lw - r_shoulder|
//              4 |rw - l_shoulder|  5 |lw - l_hip|  6 |rw - r_hip|
//              7 |la - ra|  8 |lw - la|  9 |rw - ra|          (heights)
//   heights    10/11 wrist y - head y (l, r), 12/13 wrist y - shoulder y,
//              14/15 wrist y - hip y, 16/17 ankle y - lower ankle y
//   offsets    18/19 wrist z - chest z (forward; l, r), 20/21 outward
//              offset of the wrist from the chest (l: x - chest x,
//              r: chest x - x)
//   flexion    22/23 elbow (l, r), 24/25 knee: cosine of the angle between
//              the upper and the lower bone (1 = straight)
// (l/r = left/right, w = wrist, a = ankle.) Mirroring the clip swaps the
// left and right entries of every pair and changes nothing else.
//
// Thread-safety: pure functions.
#pragma once

#include <cstddef>
#include <cstdint>

namespace mocapdb::features {

constexpr int kRelationalDim = 26;
constexpr int kRelationalRowDim = 2 * kRelationalDim;

enum class RelationalSubset : std::uint8_t { kDistances, kHeights, kOffsets, kFlexion };
constexpr int kRelationalSubsets = 4;
struct SubsetRange {
  int begin, end;
};
constexpr SubsetRange subset_range(RelationalSubset s) {
  switch (s) {
    case RelationalSubset::kDistances: return {0, 10};
    case RelationalSubset::kHeights: return {10, 18};
    case RelationalSubset::kOffsets: return {18, 22};
    case RelationalSubset::kFlexion: return {22, 26};
  }
  return {0, 0};
}

// One frame: kRelationalDim values from one raw kFeatureDim row.
// REQUIRES: row finite (compute_features guarantees it).
void relational_values(const float* row, float* out);

// A clip: frames raw kFeatureDim rows -> frames x kRelationalRowDim.
// REQUIRES: fps > 0.
void relational_rows(const float* rows, std::uint32_t frames, double fps, float* out);

}  // namespace mocapdb::features
