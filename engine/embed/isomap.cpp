#include "engine/embed/isomap.h"

#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <numeric>
#include <string>

#include "engine/embed/geodesic.h"
#include "engine/embed/knn.h"
#include "engine/embed/mds.h"
#include "engine/embed/neighbor_graph.h"
#include "engine/embed/parallel.h"

namespace mocapdb::embed {
namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

Status check_finite(const float* X, size_t m, size_t D, const char* what) {
  for (size_t r = 0; r < m; ++r)
    for (size_t c = 0; c < D; ++c)
      if (!std::isfinite(X[r * D + c]))
        return Status::InvalidArgument(std::string(what) + ": non-finite value at row " +
                                       std::to_string(r) + ", column " + std::to_string(c));
  return Status::OK();
}

// Distinct rows in first-occurrence order (-0 and +0 are the same value).
std::vector<float> distinct_rows(const float* X, size_t n, size_t D, size_t* kept) {
  std::vector<float> rows(X, X + n * D);
  for (float& v : rows) v += 0.0f;  // -0 -> +0, so bytes compare like values
  std::vector<uint64_t> hash(n);
  for (size_t r = 0; r < n; ++r) {
    uint64_t h = 1469598103934665603ULL;
    const auto* bytes = reinterpret_cast<const unsigned char*>(rows.data() + r * D);
    for (size_t b = 0; b < D * sizeof(float); ++b) h = (h ^ bytes[b]) * 1099511628211ULL;
    hash[r] = h;
  }
  std::vector<size_t> order(n);
  std::iota(order.begin(), order.end(), size_t{0});
  std::sort(order.begin(), order.end(), [&](size_t a, size_t b) {
    return hash[a] != hash[b] ? hash[a] < hash[b] : a < b;
  });
  std::vector<char> keep(n, 1);
  for (size_t i = 0; i < n; ++i) {
    for (size_t j = i + 1; j < n && hash[order[j]] == hash[order[i]]; ++j) {
      if (keep[order[j]] && std::memcmp(rows.data() + order[i] * D, rows.data() + order[j] * D,
                                        D * sizeof(float)) == 0)
        keep[order[j]] = 0;
    }
  }
  size_t out = 0;
  for (size_t r = 0; r < n; ++r) {
    if (!keep[r]) continue;
    if (out != r) std::memmove(rows.data() + out * D, rows.data() + r * D, D * sizeof(float));
    ++out;
  }
  rows.resize(out * D);
  *kept = out;
  return rows;
}

Status check_params(const IsomapParams& p, size_t rows, size_t input_rows) {
  const std::string distinct = std::to_string(rows) + " distinct training rows (of " +
                               std::to_string(input_rows) + ")";
  if (p.n_neighbors < 1) return Status::InvalidArgument("isomap: n_neighbors must be >= 1");
  if (static_cast<size_t>(p.n_neighbors) >= rows)
    return Status::InvalidArgument("isomap: n_neighbors=" + std::to_string(p.n_neighbors) +
                                   " must be smaller than the " + distinct);
  if (p.dims < 1) return Status::InvalidArgument("isomap: dims must be >= 1");
  if (static_cast<size_t>(p.dims) >= rows)
    return Status::InvalidArgument("isomap: dims=" + std::to_string(p.dims) +
                                   " must be smaller than the " + distinct);
  if (static_cast<size_t>(p.dims) > IsomapModel::kMaxDims)
    return Status::InvalidArgument("isomap: dims=" + std::to_string(p.dims) + " exceeds the limit of " +
                                   std::to_string(IsomapModel::kMaxDims));
  if (p.threads < 0) return Status::InvalidArgument("isomap: threads must be >= 0");
  if (rows > IsomapModel::kMaxTrainingRows)
    return Status::InvalidArgument("isomap: " + distinct + " exceed the limit of " +
                                   std::to_string(IsomapModel::kMaxTrainingRows));
  return Status::OK();
}

}  // namespace

IsomapModel::IsomapModel() = default;
IsomapModel::IsomapModel(IsomapModel&&) noexcept = default;
IsomapModel& IsomapModel::operator=(IsomapModel&&) noexcept = default;
IsomapModel::~IsomapModel() = default;

Result<IsomapModel> IsomapModel::train(const float* X, size_t n, size_t D,
                                       const IsomapParams& params, IsomapTrainInfo* info) {
  IsomapTrainInfo local;
  if (info == nullptr) info = &local;
  *info = IsomapTrainInfo{};
  info->input_rows = n;
  if (n < 2) return Status::InvalidArgument("isomap: need at least 2 training rows, got " + std::to_string(n));
  if (D == 0) return Status::InvalidArgument("isomap: training rows have 0 columns");
  if (X == nullptr) return Status::InvalidArgument("isomap: null training matrix");
  MOCAPDB_RETURN_IF_ERROR(check_finite(X, n, D, "isomap training"));

  IsomapModel model;
  model.params_ = params;
  model.input_dims_ = D;
  model.training_ = distinct_rows(X, n, D, &model.n_);
  info->duplicates_removed = n - model.n_;
  MOCAPDB_RETURN_IF_ERROR(check_params(params, model.n_, n));
  const size_t k = static_cast<size_t>(params.n_neighbors);

  auto t0 = Clock::now();
  KnnSearcher searcher(model.training_.data(), model.n_, D);
  NeighborGraphInfo graph_info;
  NeighborGraph graph = build_neighbor_graph(searcher, model.training_.data(), k, params.threads, &graph_info);
  info->components = graph_info.components;
  info->bridges = graph_info.bridges;
  info->exact_scans = graph_info.exact_scans;
  info->edges = graph.arcs.size() / 2;
  model.knn_radius_ = graph_info.knn_radius;
  info->seconds_knn = seconds_since(t0);

  t0 = Clock::now();
  MOCAPDB_RETURN_IF_ERROR(all_pairs_geodesic(graph, params.threads, &model.geodesic_));
  for (float g : model.geodesic_)
    if (!std::isfinite(g))
      return Status::InvalidArgument("isomap: geodesic distances overflow float (feature values too large)");
  info->seconds_geodesic = seconds_since(t0);

  t0 = Clock::now();
  auto spectrum = classical_mds(model.geodesic_.data(), model.n_, static_cast<size_t>(params.dims), params.threads);
  if (!spectrum.ok()) return spectrum.status();
  model.eigenvalues_ = std::move(spectrum->eigenvalues);
  model.eigenvectors_ = std::move(spectrum->eigenvectors);
  model.column_mean_sq_ = std::move(spectrum->column_mean_sq);
  info->mds_matvecs = spectrum->matvecs;
  info->seconds_mds = seconds_since(t0);

  const size_t d = model.dims();
  model.training_embedding_.resize(model.n_ * d);
  for (size_t i = 0; i < model.n_; ++i)
    for (size_t c = 0; c < d; ++c)
      model.training_embedding_[i * d + c] =
          static_cast<float>(std::sqrt(model.eigenvalues_[c]) * model.eigenvectors_[i * d + c]);
  model.finish();
  return model;
}

void IsomapModel::finish() {
  const size_t d = dims();
  projected_mean_.assign(d, 0.0);
  scale_.resize(d);
  for (size_t i = 0; i < n_; ++i)
    for (size_t c = 0; c < d; ++c) projected_mean_[c] += eigenvectors_[i * d + c] * column_mean_sq_[i];
  for (size_t c = 0; c < d; ++c) scale_[c] = 1.0 / (2.0 * std::sqrt(eigenvalues_[c]));
  searcher_ = std::make_unique<KnnSearcher>(training_.data(), n_, input_dims_);
}

}  // namespace mocapdb::embed
