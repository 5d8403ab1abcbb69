// One query against one candidate: bounds, then the abandoning distance.
// Internal to the scans.
#pragma once

#include "engine/distance/scan.h"

namespace mocapdb::distance {

// Per-thread counters, summed into ScanStats at the end of a scan.
struct CascadeCounters {
  uint64_t pruned = 0, computed = 0, abandoned = 0;
};

// Holds what a query needs precomputed (its summary). Thread-safe for
// concurrent evaluate() calls with distinct workspaces and counters.
class Cascade {
 public:
  Cascade(const SequenceSet& set, SeqView q, const DistanceParams& params, BoundCascade bounds);

  // The lower bound on distance(q, candidate i) in root units (0 if none),
  // stopping early once it exceeds `threshold`.
  double lower_bound(size_t i, double threshold, Workspace& ws) const;

  // distance(q, candidate i), or +inf when it provably exceeds threshold
  // (pruned by a bound or abandoned). A finite result equals
  // compute(q, view(i), params, inf) bit for bit.
  double evaluate(size_t i, double threshold, Workspace& ws, CascadeCounters& counters) const;

 private:
  double evaluate_dtw(size_t i, double threshold, Workspace& ws, CascadeCounters& counters) const;

  const SequenceSet& set_;
  SeqView q_;
  DistanceParams params_;
  BoundCascade bounds_;
  SeqSummary q_summary_;
};

}  // namespace mocapdb::distance
