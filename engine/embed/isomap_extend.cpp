// IsomapModel::extend — Eq. 3 in batch form.
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <string>

#include "engine/embed/isomap.h"
#include "engine/embed/knn.h"
#include "engine/embed/parallel.h"

namespace mocapdb::embed {
namespace {

using RowMatrixD = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

struct ExtendScratch {
  KnnScratch knn;
  std::vector<uint32_t> index;  // block x k
  std::vector<double> dist;     // block x k
  std::vector<float> tilde;     // n: D~(x, .) for one row
  RowMatrixD squared;           // block x n: D~^2
  RowMatrixD projected;         // block x dims
};

// tilde_i = min_p ( dist_p + G(idx_p, i) ): the geodesic through the
// neighbours. The first neighbour initialises; a training row's own row
// enters with distance exactly 0.
void geodesic_through_neighbours(const float* geodesic, size_t n, const uint32_t* idx,
                                 const double* dist, size_t k, float* __restrict tilde) {
  const float* g0 = geodesic + static_cast<size_t>(idx[0]) * n;
  const float d0 = static_cast<float>(dist[0]);
  for (size_t i = 0; i < n; ++i) tilde[i] = d0 + g0[i];
  for (size_t p = 1; p < k; ++p) {
    const float* __restrict g = geodesic + static_cast<size_t>(idx[p]) * n;
    const float dp = static_cast<float>(dist[p]);
    for (size_t i = 0; i < n; ++i) tilde[i] = std::min(tilde[i], dp + g[i]);
  }
}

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
    s.tilde.resize(n_);
    s.squared.resize(static_cast<Eigen::Index>(mb), static_cast<Eigen::Index>(n_));
    searcher_->search(X + begin * D, mb, k, KnnExclusion{}, s.index.data(), s.dist.data(), s.knn);
    for (size_t r = 0; r < mb; ++r) {
      geodesic_through_neighbours(geodesic_.data(), n_, s.index.data() + r * k, s.dist.data() + r * k,
                                  k, s.tilde.data());
      double* sq = s.squared.data() + r * n_;
      for (size_t i = 0; i < n_; ++i) sq[i] = static_cast<double>(s.tilde[i]) * s.tilde[i];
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
