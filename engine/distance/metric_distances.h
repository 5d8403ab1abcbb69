// The metric elastic distances (ERP, TWED) and Euclidean on resampled
// sequences. Internal; call them through compute(). All return the distance
// in root units, or +inf once a row minimum exceeds abandon_above.
#pragma once

#include <vector>

#include "engine/distance/distance.h"

namespace mocapdb::distance {

// Edit distance with real penalty (Chen & Ng 2004), gap g = origin,
// Euclidean frame cost. Unbanded (a band would break the triangle inequality).
double erp(SeqView a, SeqView b, double abandon_above, Workspace& ws);

// ERP restricted to the DTW band rule of distance.h (Band): cell (i, j) of
// the frames is matched only inside the band; the gap-only boundary row and
// column stay open. Not a metric (the band breaks the triangle inequality);
// band >= 1 equals erp() bit for bit. For the fused DTW+ERP distance.
// sq_costs, when given, holds every band cell's squared frame distance row
// by row (dtw_squared's kept_costs for the same a, b and band); they are
// turned into their roots in place and used instead of recomputing them:
// the buffer is used up (one call per dtw_squared).
double erp_banded(SeqView a, SeqView b, double band, double abandon_above, Workspace& ws,
                  float* sq_costs = nullptr);

// The DTW distance of params given its plain DTW part `dtw`: dtw itself when
// params.erp_factor() is 0, else dtw + factor * erp_banded(), the ERP part
// abandoned against what abandon_above leaves (+inf only when the sum
// provably exceeds it; a finite result never depends on abandon_above).
double add_erp_term(SeqView a, SeqView b, const DistanceParams& params, double dtw, double abandon_above,
                    Workspace& ws, float* sq_costs = nullptr);

// The plain scalar baseline `bench query` times erp_banded against (never
// used by queries), as dtw_reference_full_matrix is DTW's: the full
// (n + 1) x (m + 1) matrix of doubles in `matrix`, frame costs summed in
// double, band cells matched, the gap-only boundary row and column open.
// Returns ERP_band; *cells gets the band cells.
double erp_banded_reference_full_matrix(SeqView a, SeqView b, double band, std::vector<double>& matrix,
                                        uint64_t* cells = nullptr);

// The erp_scale a database stores: the median plain DTW distance over the
// median banded ERP distance of up to `pairs` pairs of `seqs` drawn by a
// fixed generator (the same sequences give the same scale, bit for bit).
// 0 when fewer than two sequences or every ERP distance is 0.
double erp_scale_for(const std::vector<SeqView>& seqs, double band, size_t pairs = 1000);

// Time-warp edit distance (Marteau 2009), time stamps = frame index,
// Euclidean frame cost, both sequences padded with a zero frame at time 0.
// Abandons when every cell of a row plus the deletions still needed to
// reach the corner (>= nu + lambda each) exceeds abandon_above.
double twed(SeqView a, SeqView b, double nu, double lambda, double abandon_above, Workspace& ws);

// Both sequences linearly resampled to `length` frames, then the Euclidean
// distance between the two length x dims arrays. REQUIRES: length >= 2.
double euclidean_resampled(SeqView a, SeqView b, uint32_t length, double abandon_above,
                           Workspace& ws);

// TWED >= |n - m| * (nu + lambda): at least that many deletions.
inline double twed_length_bound(uint32_t n, uint32_t m, double nu, double lambda) {
  return (n > m ? n - m : m - n) * (nu + lambda);
}

// Linear resampling of s to `length` frames into out (length*dims floats):
// frame k samples time k*(frames-1)/(length-1).
void resample_linear(SeqView s, uint32_t length, float* out);

}  // namespace mocapdb::distance
