// Classical MDS on a geodesic matrix (METHOD.md §2 step 3): double centring
// of -1/2 D^2 and its top-d eigenpairs with Spectra's Lanczos solver (a
// partial decomposition, never a full n x n one). The centred kernel is never
// formed: each Lanczos product computes -1/2 J (D o D) (J x) from the float
// geodesics (squares and sums in double), parallel over rows, each row summed
// in a fixed order, so the result is the same for every thread count.
//
// Negative and tiny eigenvalues: geodesics are not Euclidean, so the centred
// kernel has negative eigenvalues; the top-d algebraic eigenvalues are taken
// and if any of them is not clearly positive (<= kMinRelativeEigenvalue times
// the largest) the request is refused with InvalidArgument rather than
// clamped — a clamped axis would be a constant, useless coordinate. The
// threshold sits above the eigenvalue noise of float32 geodesics (relative
// rounding 6e-8 per entry gives spurious eigenvalues around 1e-7 of the
// largest on rank-deficient data), so noise is never sold as an axis.
#pragma once

#include <cstddef>
#include <vector>

#include "mocapdb/status.h"

namespace mocapdb::embed {

inline constexpr double kMinRelativeEigenvalue = 1e-5;

struct MdsSpectrum {
  std::vector<double> eigenvalues;     // dims, descending, all > 0
  std::vector<double> eigenvectors;    // n x dims row-major, unit columns; each column's
                                       // largest-magnitude entry is positive
  std::vector<double> column_mean_sq;  // c_i = (1/n) sum_j D(j,i)^2
  size_t matvecs = 0;                  // products with the n x n kernel (cost statistic)
};

// c_i of a symmetric n x n geodesic matrix, in double.
std::vector<double> column_mean_squares(const float* geodesic, size_t n, int threads);

// REQUIRES: geodesic symmetric, finite, n x n; 1 <= dims < n.
// Errors: InvalidArgument when dims exceeds the positive spectrum;
// Aborted when the eigensolver does not converge.
Result<MdsSpectrum> classical_mds(const float* geodesic, size_t n, size_t dims, int threads);

}  // namespace mocapdb::embed
