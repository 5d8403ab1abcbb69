// Reference bounds (METHOD.md §4) over stored float distances. Internal.
//
// Stored distances are floats (half the index size); every bound is widened
// by kRoundingMargin, relative, far above float rounding (2^-24), so that
// with a metric distance rounding can never prune a true result or accept a
// false one.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>

#include "engine/index/dri_query.h"

namespace mocapdb::index {

inline constexpr double kRoundingMargin = 1e-6;

// Slack s in [0, 1) relaxes the triangle inequality to
//   d(x, z) <= (d(x, y) + d(y, z)) / (1 - s),
// which DTW obeys far better with a slack proportional to the distances
// involved than with an absolute one (measured: at recall 0.99 on 5 000
// clips, 3x fewer candidates than an additive slack). s = 0 is the metric
// case. From it, for q = d(q,r) and x = d(r,x):
//   d(q, x) >= |q - x| - s * max(q, x)      d(q, x) <= (q + x) / (1 - s).

// Lower bound on d(q, s) from d(q, r) and d(r, s).
inline double lb_term(double q, double s, double slack) {
  return std::fabs(q - s) - slack * std::max(q, s) - kRoundingMargin * (q + s);
}
// (1 + margin) / (1 - slack): the factor of the upper bound.
inline double ub_factor(double slack) { return (1 + kRoundingMargin) / (1 - slack); }
// Upper bound on d(q, s), with factor = ub_factor(slack).
inline double ub_term(double q, double s, double factor) { return (q + s) * factor; }

struct Bounds {
  double lb = -std::numeric_limits<double>::infinity();
  double ub = std::numeric_limits<double>::infinity();
};

// Bounds over the references named in `list` (a clip's M_s).
inline Bounds bounds_over_list(const float* query, const float* row, const uint16_t* list, size_t n, double slack) {
  Bounds b;
  const double factor = ub_factor(slack);
  double lb = b.lb, ub = b.ub;  // locals: keeps the accumulators in registers
  for (size_t i = 0; i < n; ++i) {
    const double q = query[list[i]], s = row[list[i]];
    lb = std::max(lb, lb_term(q, s, slack));  // not fmax: no NaN here (inputs validated),
    ub = std::min(ub, ub_term(q, s, factor)); // and std::max compiles to maxsd, fmax to a call
  }
  return {lb, ub};
}

// Bounds over every reference (the one-way LAESA/Omni index; DRI survivors).
// Two independent accumulator pairs halve the loop-carried latency.
inline Bounds bounds_over_all(const float* query, const float* row, size_t m, double slack) {
  Bounds b;
  const double factor = ub_factor(slack);
  double lb0 = b.lb, lb1 = b.lb, ub0 = b.ub, ub1 = b.ub;
  size_t j = 0;
  for (; j + 2 <= m; j += 2) {
    const double q0 = query[j], s0 = row[j], q1 = query[j + 1], s1 = row[j + 1];
    lb0 = std::max(lb0, lb_term(q0, s0, slack));
    lb1 = std::max(lb1, lb_term(q1, s1, slack));
    ub0 = std::min(ub0, ub_term(q0, s0, factor));
    ub1 = std::min(ub1, ub_term(q1, s1, factor));
  }
  if (j < m) {
    lb0 = std::max(lb0, lb_term(query[j], row[j], slack));
    ub0 = std::min(ub0, ub_term(query[j], row[j], factor));
  }
  return {std::max(lb0, lb1), std::min(ub0, ub1)};
}

// §4 step 2. True when every clip of FAR_r (stored d(r,s) > t = mu + omega)
// has lb_term(qd, d(r,s), slack) > eps, so the whole set can be dropped:
// for d(r,s) > t >= qd the term is at least t (1 - slack - margin) - qd (1 + margin).
inline bool far_set_prunable(const Reference& r, double qd, double eps, double slack) {
  const double t = r.mu + r.omega;
  return t * (1 - slack - kRoundingMargin) - qd * (1 + kRoundingMargin) >= eps;
}
// Likewise for NEAR_r (stored d(r,s) < t = mu - omega): for qd > t > d(r,s)
// the term is at least qd (1 - slack - margin) - t (1 + margin).
inline bool near_set_prunable(const Reference& r, double qd, double eps, double slack) {
  const double t = r.mu - r.omega;
  return t > 0 && qd * (1 - slack - kRoundingMargin) - t * (1 + kRoundingMargin) >= eps;
}

}  // namespace mocapdb::index

namespace mocapdb::index {

// Bounds over every reference for the RefColumns::kBlock rows starting at
// `first` (a multiple of kBlock), into lb[] and ub[] (kBlock each; rows past
// the end get meaningless values). Float arithmetic: with exact float
// inputs each term is within a few float ulps (< 3e-7 (q + s)) of the
// double-precision one, inside kRoundingMargin's 1e-6 (q + s), so a metric
// still never loses an answer. Runs an AVX2 build of the same loop where
// the CPU has it (no FMA: both builds round identically).
void bounds_block(const RefColumns& cols, const float* query, size_t first, double slack, float* lb, float* ub);

}  // namespace mocapdb::index
