// Banded DTW kernel (squared form). Internal to engine/distance.
#pragma once

#include "engine/distance/distance.h"

namespace mocapdb::distance {

// How the per-row local costs are computed; both give bit-identical sums
// (same summation order per cell). kRowMajor (the default) reads b as
// stored; GCC vectorises the per-frame subtract/multiply (SLP) when dims is
// one of the compiled-in sizes (4, 6, 8, 10, 12, 16). kTransposed copies b
// to dims x frames once per call so the cost pass vectorises across
// columns; measured slower (bench/distance_bench.cpp: 7.3 vs 3.5 ns/cell at
// d = 8, ~470 cells per pair), kept for the benchmark.
enum class CostLayout : uint8_t { kRowMajor, kTransposed };

// Squared-Euclidean DTW path sum under the band rule of distance.h, or +inf
// once a row minimum (+ lb_suffix[i+1] when given) exceeds abandon_sq.
// lb_suffix, when non-null, has a.frames+1 entries with lb_suffix[a.frames] == 0
// and lb_suffix[i] a lower bound on the cost of rows i.. of any band path.
// Memory: two rows of b.frames+1 doubles in ws; no allocation once ws has grown.
// kept_costs, when non-null: if the band has at most ws.max_kept_costs cells,
// every cell's squared cost is also left in ws.band_costs, row after row,
// and *kept_costs points at them (complete only when the result is finite),
// so the ERP term of the same pair (erp_banded's sq_costs) need not compute
// them again; else *kept_costs = nullptr.
double dtw_squared(SeqView a, SeqView b, double band, double abandon_sq, const double* lb_suffix,
                   Workspace& ws, CostLayout layout = CostLayout::kRowMajor, float** kept_costs = nullptr);

// The plain scalar baseline the benchmarks time the kernel against (never
// used by queries): the full n x m matrix of doubles in `matrix`, band cells
// only (the kernel's cells), local costs summed in double. Returns the DTW
// distance (square root of the path sum), +inf when either has no frames;
// *cells gets the band cells.
double dtw_reference_full_matrix(SeqView a, SeqView b, double band, std::vector<double>& matrix,
                                 uint64_t* cells = nullptr);

// out[j - lo] = frame_sq_dist(ai, b_j) for j in [lo, hi] (vectorised for the
// compiled-in dims). Used by every DP kernel in this folder.
void sq_dist_row(const float* ai, SeqView b, uint32_t lo, uint32_t hi, float* out);

// v[t] = sqrt(v[t]) for t < count, correctly rounded (bit-identical to
// std::sqrt), four lanes at a time where SSE is available: std::sqrt alone
// does not vectorise while errno semantics are on (-fmath-errno, the default).
void sqrt_in_place(float* v, uint32_t count);

// Squared Euclidean distance between two frames of `dims` floats, summed in
// dimension order (the order every kernel and bound in this folder uses).
inline float frame_sq_dist(const float* x, const float* y, uint32_t dims) {
  float s = 0.0f;
  for (uint32_t k = 0; k < dims; ++k) {
    const float t = x[k] - y[k];
    s += t * t;
  }
  return s;
}

// The relative slack used when comparing a bound or partial sum against a
// threshold, so rounding in a bound never discards a candidate whose exact
// distance ties the threshold.
inline constexpr double kBoundSlack = 1e-9;
inline double abandon_threshold_sq(double abandon_above) {
  if (!(abandon_above < kInfinity)) return kInfinity;
  return abandon_above * abandon_above * (1.0 + kBoundSlack) + 1e-300;
}

}  // namespace mocapdb::distance
