// IsomapModel::extend — Eq. 3 in batch form.
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>

#include "engine/embed/isomap.h"
#include "engine/embed/knn.h"
#include "engine/embed/parallel.h"
#include "engine/embed/screen_kernel.h"

namespace mocapdb::embed {
namespace {

using RowMatrixD = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

struct ExtendScratch {
  KnnScratch knn;
  std::vector<uint32_t> index;       // block x k
  std::vector<double> dist;          // block x k
  std::vector<const float*> rows;    // k geodesic rows of one query's neighbours
  std::vector<float> row_dist;       // k neighbour distances (float, as added to the rows)
  RowMatrixD squared;                // block x n: D~^2
  RowMatrixD projected;              // block x dims
  size_t first_unrepresentable = SIZE_MAX;  // first row whose coordinates leave float's range
};

}  // namespace

Status IsomapModel::extend(const float* X, size_t m, float* out, float* residual) const {
  if (m == 0) return Status::OK();
  if (X == nullptr || out == nullptr) return Status::InvalidArgument("isomap extend: null input or output");
  const size_t D = input_dims_, d = dims(), k = static_cast<size_t>(params_.n_neighbors);
  // Past kMaxMagnitude the float screen of the kNN search could overflow
  // (squared norms beyond float's range); a standardised feature is O(1).
  constexpr float kMaxMagnitude = 1e17f;
  for (size_t r = 0; r < m; ++r)
    for (size_t c = 0; c < D; ++c) {
      if (!std::isfinite(X[r * D + c]))
        return Status::InvalidArgument("isomap extend: non-finite value at row " + std::to_string(r) +
                                       ", column " + std::to_string(c));
      if (std::abs(X[r * D + c]) > kMaxMagnitude)
        return Status::InvalidArgument("isomap extend: value " + std::to_string(X[r * D + c]) + " at row " +
                                       std::to_string(r) + ", column " + std::to_string(c) +
                                       " is too large to embed (beyond 1e17)");
    }

  const size_t block = KnnSearcher::kQueryBlock;
  std::vector<ExtendScratch> scratch(worker_count(m, block, params_.threads));
  Eigen::Map<const RowMatrixD> vectors(eigenvectors_.data(), static_cast<Eigen::Index>(n_),
                                       static_cast<Eigen::Index>(d));
  parallel_for(m, block, params_.threads, [&](size_t begin, size_t end, size_t worker) {
    ExtendScratch& s = scratch[worker];
    const size_t mb = end - begin;
    s.index.resize(mb * k);
    s.dist.resize(mb * k);
    s.rows.resize(k);
    s.row_dist.resize(k);
    s.squared.resize(static_cast<Eigen::Index>(mb), static_cast<Eigen::Index>(n_));
    searcher_->search(X + begin * D, mb, k, KnnExclusion{}, s.index.data(), s.dist.data(), s.knn);
    for (size_t r = 0; r < mb; ++r) {
      // D~(x, .) = min over neighbours p of (|x - x_p| + D_G(x_p, .)); a
      // training row's own geodesic row enters with distance exactly 0.
      for (size_t p = 0; p < k; ++p) {
        s.rows[p] = geodesic_.data() + static_cast<size_t>(s.index[r * k + p]) * n_;
        s.row_dist[p] = static_cast<float>(s.dist[r * k + p]);
      }
      min_plus_squared(s.rows.data(), s.row_dist.data(), k, n_, s.squared.data() + r * n_);
      if (residual != nullptr) residual[begin + r] = static_cast<float>(s.dist[r * k] / knn_radius_);
    }
    s.projected.noalias() = s.squared * vectors;
    for (size_t r = 0; r < mb; ++r)
      for (size_t c = 0; c < d; ++c) {
        double v = (projected_mean_[c] - s.projected(static_cast<Eigen::Index>(r), static_cast<Eigen::Index>(c))) *
                   scale_[c];
        if (!(std::abs(v) <= std::numeric_limits<float>::max())) {  // NaN too; casting it would be undefined
          s.first_unrepresentable = std::min(s.first_unrepresentable, begin + r);
          v = 0;
        }
        out[(begin + r) * d + c] = static_cast<float>(v);
      }
  });
  size_t bad = SIZE_MAX;
  for (const auto& s : scratch) bad = std::min(bad, s.first_unrepresentable);
  if (bad != SIZE_MAX)
    return Status::InvalidArgument("isomap extend: row " + std::to_string(bad) +
                                   " lies too far from the training rows to embed (its coordinates pass float's range)");
  return Status::OK();
}

}  // namespace mocapdb::embed
