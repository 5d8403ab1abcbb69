// Hub reduction's score (k-NN ranking by distance and a clip's neighbourhood
// radius r, weight w in [0, 1)), shared by the exact scans and the index so
// that every path ranks bit for bit alike.
#pragma once

#include <algorithm>
#include <cmath>

namespace mocapdb::distance {

// The score of distance d with offset w r: d - w r, but never below
// (1 - w) d (a clip gains at most the fraction w of its own distance), so
// scores are >= 0, an exact duplicate (d = 0) still ranks first, and the
// score never decreases with d: hub_score(LB) bounds the score of any d >= LB
// from below, hub_score(UB) from above. == d when w = 0.
inline double hub_score(double d, double offset, double weight) { return std::max(d - offset, (1 - weight) * d); }

// The distance above which the score exceeds `radius` (>= 0):
// min(radius + offset, radius / (1 - w)), widened by a few ulps so that a
// score that rounds to the radius is still computed. == radius when offset == 0.
inline double hub_abandon_at(double radius, double offset, double weight) {
  if (offset == 0) return radius;
  return std::min(radius + offset, radius / (1 - weight)) + 1e-12 * (std::fabs(radius) + offset);
}

}  // namespace mocapdb::distance
