// IsomapModel::extend — Eq. 3 in batch form.
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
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
};

}  // namespace

Status IsomapModel::extend(const float* X, size_t m, float* out, float* residual) const {
  if (m == 0) return Status::OK();
  if (X == nullptr || out == nullptr) return Status::InvalidArgument("isomap extend: null input or output");
  const size_t D = input_dims_, d = dims(), k = static_cast<size_t>(params_.n_neighbors);
  for (size_t r = 0; r < m; ++r)
    for (size_t c = 0; c < D; ++c)
      if (!std::isfinite(X[r * D + c]))
        return Status::InvalidArgument("isomap extend: non-finite value at row " + std::to_string(r) +
                                       ", column " + std::to_string(c));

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
      for (size_t c = 0; c < d; ++c)
        out[(begin + r) * d + c] =
            static_cast<float>((projected_mean_[c] - s.projected(static_cast<Eigen::Index>(r),
                                                                 static_cast<Eigen::Index>(c))) * scale_[c]);
  });
  return Status::OK();
}

}  // namespace mocapdb::embed
