// Reference bounds (METHOD.md §4) over stored float distances. Internal.
//
// Stored distances are floats (half the index size); every bound is widened
// by kRoundingMargin, relative, far above float rounding (2^-24), so that
// with a metric distance rounding can never prune a true result or accept a
// false one. The slack for non-metric distances is applied by the callers.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>

#include "engine/index/dri.h"

namespace mocapdb::index {

inline constexpr double kRoundingMargin = 1e-6;

// Lower bound on d(q, s) from d(q, r) and d(r, s): |d(q,r) - d(r,s)|.
inline double lb_term(double q, double s) { return std::fabs(q - s) - kRoundingMargin * (q + s); }
// Upper bound on d(q, s): d(q,r) + d(r,s).
inline double ub_term(double q, double s) { return (q + s) * (1 + kRoundingMargin); }

struct Bounds {
  double lb = -std::numeric_limits<double>::infinity();
  double ub = std::numeric_limits<double>::infinity();
};

// Bounds over the references named in `list` (a clip's M_s).
inline Bounds bounds_over_list(const float* query, const float* row, const uint16_t* list, size_t n) {
  Bounds b;
  double lb = b.lb, ub = b.ub;  // locals: keeps the accumulators in registers
  for (size_t i = 0; i < n; ++i) {
    const double q = query[list[i]], s = row[list[i]];
    lb = std::max(lb, lb_term(q, s));  // not fmax: no NaN here (inputs validated),
    ub = std::min(ub, ub_term(q, s));  // and std::max compiles to maxsd, fmax to a call
  }
  return {lb, ub};
}

// Bounds over every reference (the one-way LAESA/Omni index; DRI survivors).
// Two independent accumulator pairs halve the loop-carried latency.
inline Bounds bounds_over_all(const float* query, const float* row, size_t m) {
  Bounds b;
  double lb0 = b.lb, lb1 = b.lb, ub0 = b.ub, ub1 = b.ub;
  size_t j = 0;
  for (; j + 2 <= m; j += 2) {
    const double q0 = query[j], s0 = row[j], q1 = query[j + 1], s1 = row[j + 1];
    lb0 = std::max(lb0, lb_term(q0, s0));
    lb1 = std::max(lb1, lb_term(q1, s1));
    ub0 = std::min(ub0, ub_term(q0, s0));
    ub1 = std::min(ub1, ub_term(q1, s1));
  }
  if (j < m) {
    lb0 = std::max(lb0, lb_term(query[j], row[j]));
    ub0 = std::min(ub0, ub_term(query[j], row[j]));
  }
  return {std::max(lb0, lb1), std::min(ub0, ub1)};
}

// §4 step 2. True when every clip of FAR_r (stored d(r,s) > mu + omega) has
// lb_term(qd, d(r,s)) - slack > eps, so the whole set can be dropped.
inline bool far_set_prunable(const Reference& r, double qd, double eps, double slack) {
  const double t = r.mu + r.omega;
  return t * (1 - kRoundingMargin) - qd * (1 + kRoundingMargin) - slack >= eps;
}
// Likewise for NEAR_r (stored d(r,s) < mu - omega).
inline bool near_set_prunable(const Reference& r, double qd, double eps, double slack) {
  const double t = r.mu - r.omega;
  return t > 0 && qd * (1 - kRoundingMargin) - t * (1 + kRoundingMargin) - slack >= eps;
}

}  // namespace mocapdb::index
