// Isomap training and its out-of-sample extension (METHOD.md §2; issue 3).
//
// Training: exact kNN graph (blocked GEMM screening, exact re-ranking),
// symmetrised, components joined through their closest pairs; Dijkstra from
// every node (parallel); classical MDS with a partial eigensolver.
// Extension (paper Eq. 3, Bengio et al.), batch form:
//   D~(x, x_i) = min_{j in kNN(x)} ( |x - x_j| + D_G(x_j, x_i) )
//   e_k(x)     = 1/(2 sqrt(l_k)) * sum_i v_ik (c_i - D~(x, x_i)^2)
// computed as one product of the D~^2 block with the eigenvectors. Training
// rows go through the very same code: for a training row, kNN(x) contains the
// row itself at distance exactly 0, so D~ equals its geodesic row and the
// result is its training embedding sqrt(l_k) v_ik up to the eigensolver's
// tolerance (tests: relative error <= 1e-5).
//
// Exact duplicate training rows are collapsed before training (a duplicate
// would be the same point with two graph positions): n() counts distinct rows.
//
// Thread-safety: an IsomapModel is immutable once built; all const methods
// may be called concurrently. Move-only (the kNN index points into its arrays).
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "mocapdb/status.h"

namespace mocapdb::embed {

class KnnSearcher;

struct IsomapParams {
  int n_neighbors = 10;  // k of the neighbour graph and of the extension's kNN
  int dims = 8;          // d, the embedding dimension
  int threads = 0;       // worker threads for train() and extend(); 0 = hardware
};

// What training found; informational, not part of the stored model.
struct IsomapTrainInfo {
  size_t input_rows = 0;        // rows given to train()
  size_t duplicates_removed = 0;
  size_t components = 1;        // of the kNN graph before joining
  size_t bridges = 0;           // edges added to join components
  size_t exact_scans = 0;       // kNN queries settled by the exact fallback
  size_t edges = 0;             // undirected edges of the joined graph
  size_t mds_matvecs = 0;       // eigensolver products with the n x n kernel
  double seconds_knn = 0, seconds_geodesic = 0, seconds_mds = 0;
};

class IsomapModel {
 public:
  // Largest number of distinct training rows. Memory: the model keeps n^2
  // floats (geodesics); training needs little more (~4 n^2 bytes plus O(n k)
  // scratch: MDS works on the float matrix in place), e.g. 0.26 GB at
  // n = 8 000. The bound keeps a stored model (one FlatBuffer holding the
  // geodesics, 1 GiB at the bound) under FlatBuffers' 2 GiB.
  static constexpr size_t kMaxTrainingRows = 16384;
  // Largest embedding dimension (the eigenvectors are n x dims doubles).
  static constexpr size_t kMaxDims = 1024;

  // X: n x D row-major training features.
  // Errors (InvalidArgument, with the reason): n < 2, D == 0, non-finite
  // value (row and column named), k < 1, k >= distinct rows, dims < 1,
  // dims >= distinct rows, dims > kMaxDims, dims beyond the positive spectrum, threads < 0,
  // more than kMaxTrainingRows distinct rows. Aborted if the eigensolver
  // fails to converge.
  static Result<IsomapModel> train(const float* X, size_t n, size_t D, const IsomapParams& params,
                                   IsomapTrainInfo* info = nullptr);

  // Rebuilds a model from its arrays (as returned by the accessors below).
  // Validates every shape, that all values are finite, geodesics symmetric,
  // non-negative with zero diagonal, eigenvalues positive and descending,
  // eigenvectors orthonormal, column_mean_sq and training_embedding
  // consistent with the rest; Corruption (naming the array) otherwise.
  // params.threads is taken as given; n_neighbors/dims must match the arrays.
  static Result<IsomapModel> from_arrays(const IsomapParams& params, size_t n, size_t input_dims,
                                         std::span<const float> training,
                                         std::span<const float> geodesic,
                                         std::span<const double> eigenvalues,
                                         std::span<const double> eigenvectors,
                                         std::span<const double> column_mean_sq,
                                         double knn_radius,
                                         std::span<const float> training_embedding);

  // Embeds m new rows (m x input_dims, row-major) into out (m x dims).
  // residual (optional, m entries): distance to the nearest training row
  // divided by knn_radius() — ~1 or below on the training manifold, large
  // for data the model has not seen (drift).
  // Errors: InvalidArgument for null pointers with m > 0, a non-finite
  // value or one beyond 1e17 in magnitude, or a row so far from the training
  // rows that its coordinates pass float's range (row named); out is then
  // unspecified.
  Status extend(const float* X, size_t m, float* out, float* residual = nullptr) const;

  size_t n() const { return n_; }
  size_t input_dims() const { return input_dims_; }
  size_t dims() const { return static_cast<size_t>(params_.dims); }
  int n_neighbors() const { return params_.n_neighbors; }
  const IsomapParams& params() const { return params_; }

  // Views valid while the model lives (and is not moved from).
  std::span<const float> training() const { return training_; }              // n x D
  std::span<const float> geodesic() const { return geodesic_; }              // n x n
  std::span<const double> eigenvalues() const { return eigenvalues_; }       // dims
  std::span<const double> eigenvectors() const { return eigenvectors_; }     // n x dims
  std::span<const double> column_mean_sq() const { return column_mean_sq_; } // n (c_i)
  // Median over training rows of the distance to the k-th nearest other row.
  double knn_radius() const { return knn_radius_; }
  std::span<const float> training_embedding() const { return training_embedding_; }  // n x dims

  IsomapModel(IsomapModel&&) noexcept;
  IsomapModel& operator=(IsomapModel&&) noexcept;
  ~IsomapModel();

 private:
  IsomapModel();
  void finish();  // builds the kNN index and the extension's constants

  IsomapParams params_;
  size_t n_ = 0, input_dims_ = 0;
  std::vector<float> training_, geodesic_, training_embedding_;
  std::vector<double> eigenvalues_, eigenvectors_, column_mean_sq_;
  double knn_radius_ = 0;
  // Derived: sum_i v_ik c_i and 1/(2 sqrt(l_k)).
  std::vector<double> projected_mean_, scale_;
  std::unique_ptr<KnnSearcher> searcher_;
};

}  // namespace mocapdb::embed
