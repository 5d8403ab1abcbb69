// PCA baseline with the same extend() contract as IsomapModel, for the
// Isomap-vs-PCA retrieval comparison: e(x) = W (x - mean), W the top-d
// principal axes of the training rows (rows of W orthonormal, each with its
// largest-magnitude entry positive).
//
// Residual (drift): a row's reconstruction error ||(x - mean) - W^T W (x - mean)||
// divided by its RMS over the training rows (the square root of the
// discarded variance), so ~1 for rows like the training ones, larger for
// motion the model has not seen — the analogue of Isomap's residual.
//
// Thread-safety: immutable once built; const methods may run concurrently.
#pragma once

#include <cstddef>
#include <span>
#include <vector>

#include "mocapdb/status.h"

namespace mocapdb::embed {

class PcaModel {
 public:
  // X: n x D row-major. Errors (InvalidArgument): n < 2, D == 0, non-finite
  // value (row named), dims < 1, dims > min(D, n - 1), or dims beyond the
  // directions with non-zero variance.
  static Result<PcaModel> train(const float* X, size_t n, size_t D, int dims);

  // Validates shapes, finiteness, orthonormal components and positive
  // descending variances; Corruption otherwise.
  // residual_rms: the training RMS reconstruction error (0 = unknown: every
  // residual is then 0; models stored before it existed).
  static Result<PcaModel> from_arrays(size_t input_dims, int dims, std::span<const double> mean,
                                      std::span<const double> components,
                                      std::span<const double> variances, double residual_rms = 0);

  // out: m x dims; residual (optional, m entries): see the top. Errors:
  // InvalidArgument for null pointers with m > 0 or a non-finite value (row named).
  Status extend(const float* X, size_t m, float* out, float* residual = nullptr) const;

  size_t input_dims() const { return input_dims_; }
  size_t dims() const { return dims_; }
  std::span<const double> mean() const { return mean_; }              // D
  std::span<const double> components() const { return components_; }  // dims x D
  std::span<const double> variances() const { return variances_; }    // dims, descending
  double residual_rms() const { return residual_rms_; }

 private:
  PcaModel() = default;
  size_t input_dims_ = 0, dims_ = 0;
  std::vector<double> mean_, components_, variances_;
  double residual_rms_ = 0;
};

}  // namespace mocapdb::embed
