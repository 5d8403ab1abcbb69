// The metric elastic distances (ERP, TWED) and Euclidean on resampled
// sequences. Internal; call them through compute(). All return the distance
// in root units, or +inf once a row minimum exceeds abandon_above.
#pragma once

#include "engine/distance/distance.h"

namespace mocapdb::distance {

// Edit distance with real penalty (Chen & Ng 2004), gap g = origin,
// Euclidean frame cost. Unbanded (a band would break the triangle inequality).
double erp(SeqView a, SeqView b, double abandon_above, Workspace& ws);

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
