// One query against one candidate: bounds, then the abandoning distance.
// Internal to the scans and to the index path of engine/db (its candidates).
#pragma once

#include <cmath>

#include "engine/distance/lower_bounds.h"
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

  // A bound on distance(q, candidate i) from LB_Kim over entry `entry` of
  // an endpoint table holding candidate i's sequence, plus the ERP term's
  // share (its factor x the ERP sums bound; O(dims), the set's frame sums
  // only): what a caller can take for many candidates before touching their
  // frames. The LB_Kim part is shrunk by 1e-6 for the DTW's own summation
  // order against this float-cost sum (neither contracts to FMA:
  // CMakeLists.txt), the ERP part as evaluate() shrinks it.
  double endpoint_bound(const EndpointTable& table, size_t entry, size_t i) const;

  // out[l] = endpoint_bound(table, block * kLanes + l, i) for the block's
  // entries, bit for bit, where i is the entry's sequence and the table
  // holds that sequence's ERP sums (+inf past the last entry): kLanes
  // entries per vector operation (lb_kim_block_sq, erp_sums_bound_block).
  // A table without sums leaves the ERP term's share out (LB_Kim alone:
  // still a bound, not the same value). REQUIRES: out holds
  // EndpointTable::kLanes doubles.
  void endpoint_bounds_block(const EndpointTable& table, size_t block, double* out) const;

  // Hints the cache to load what the bounds read first for candidate i
  // (the set is larger than the caches; the bounds are memory bound).
  void prefetch(size_t i) const;
  // The stages before prefetch(i) for candidates visited out of order
  // (SequenceSet::prefetch_entry, then prefetch_frames).
  void prefetch_entry(size_t i) const { set_.prefetch_entry(i); }
  void prefetch_frames(size_t i) const { set_.prefetch_frames(i); }

 private:
  double evaluate_dtw(size_t i, double threshold, Workspace& ws, CascadeCounters& counters) const;

  // LB_Keogh's envelope frame per query row, for candidates of m frames
  // whose envelope radius is cover_radius_[m] (empty when not built).
  const int32_t* cover_for(uint32_t m, uint32_t radius) const;
  void build_cover_tables();

  const SequenceSet& set_;
  SeqView q_;
  DistanceParams params_;
  BoundCascade bounds_;
  SeqSummary q_summary_;  // ERP only: frame sums of the query (empty when its dims differ from the set's)
  double erp_bound(size_t i) const;  // ERP lower bound of the query and sequence i (0 without sums)
  std::vector<std::vector<int32_t>> cover_;
  std::vector<uint32_t> cover_radius_;
};

}  // namespace mocapdb::distance
