// Linear discriminant analysis: the tag-supervised part of the embedding.
// From labelled rows (class = a tag value of the clip a frame comes from) it
// finds the directions W (dims x D) that maximise between-class over
// within-class scatter,
//   Sb w = lambda (Sw + regularization * trace(Sw) / D * I) w,
// both scatters per row (divided by the row count), so that a direction's
// within-class variance is ~1 (w^T (Sw + reg) w = 1). A row projects to
//   e(x) = weight * W (x - mean).
// At most classes - 1 directions carry information; fit() keeps
// min(dims, classes - 1).
//
// Thread-safety: LdaAccumulator is not thread-safe (one builder); LdaModel
// is immutable once built and its const methods may run concurrently.
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <span>
#include <vector>

#include "mocapdb/status.h"

namespace mocapdb::embed {

// Streams labelled rows into the sufficient statistics (per-class sums and
// counts, the uncentred scatter sum x x^T); memory O(D^2 + classes * D)
// whatever the number of rows.
class LdaAccumulator {
 public:
  explicit LdaAccumulator(std::size_t input_dims);
  // rows: n x D row-major, all of class `label`. InvalidArgument for a null
  // pointer with n > 0 or a non-finite value (nothing is added then).
  Status add(const float* rows, std::size_t n, std::uint32_t label);
  std::size_t input_dims() const { return dims_; }
  std::size_t rows() const { return rows_; }
  std::size_t classes() const { return classes_.size(); }

 private:
  friend class LdaModel;
  std::size_t dims_ = 0, rows_ = 0;
  std::vector<double> scatter_;  // D x D, lower triangle filled
  struct ClassSum {
    std::vector<double> sum;
    double count = 0;
  };
  std::map<std::uint32_t, ClassSum> classes_;
};

class LdaModel {
 public:
  static constexpr float kMaxWeight = 1e6f;

  // FailedPrecondition when fewer than 2 classes (or not more rows than
  // classes) were added, or the rows have no within-class variance;
  // InvalidArgument for dims < 1, regularization not > 0 (an unregularised
  // scatter is singular for constant slots) or a weight outside (0, 1e6].
  static Result<LdaModel> fit(const LdaAccumulator& acc, int dims, double regularization, float weight);

  // Validates shapes, finiteness, weight in (0, 1e6] and non-negative
  // descending eigenvalues; Corruption otherwise.
  static Result<LdaModel> from_arrays(std::size_t input_dims, int dims, std::span<const double> mean,
                                      std::span<const double> directions, std::span<const double> eigenvalues,
                                      float weight);

  // X: m x D row-major; writes dims() values of row t at out + t * out_stride.
  // InvalidArgument for null pointers with m > 0 or out_stride < dims().
  Status project(const float* X, std::size_t m, float* out, std::size_t out_stride) const;

  std::size_t input_dims() const { return input_dims_; }
  std::size_t dims() const { return dims_; }
  float weight() const { return weight_; }
  std::span<const double> mean() const { return mean_; }              // D
  std::span<const double> directions() const { return directions_; }  // dims x D
  std::span<const double> eigenvalues() const { return eigenvalues_; }  // dims, descending

 private:
  LdaModel() = default;
  std::size_t input_dims_ = 0, dims_ = 0;
  float weight_ = 1;
  std::vector<double> mean_, directions_, eigenvalues_;
};

}  // namespace mocapdb::embed
