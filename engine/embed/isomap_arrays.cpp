// IsomapModel::from_arrays — rebuilding a stored model. Stored bytes are
// hostile: every shape, value and cross-array invariant is checked, and a
// failure is Corruption naming the array, never a crash or a wrong answer.
#include <algorithm>
#include <cmath>
#include <string>

#include "engine/embed/isomap.h"
#include "engine/embed/mds.h"

namespace mocapdb::embed {
namespace {

Status corrupt(const std::string& what) { return Status::Corruption("isomap model: " + what); }

template <typename T>
Status check_array(std::span<const T> a, size_t expected, const char* name) {
  if (a.size() != expected)
    return corrupt(std::string(name) + " has " + std::to_string(a.size()) + " values, expected " +
                   std::to_string(expected));
  for (size_t i = 0; i < a.size(); ++i)
    if (!std::isfinite(a[i])) return corrupt(std::string(name) + " value " + std::to_string(i) + " is not finite");
  return Status::OK();
}

Status check_shapes(const IsomapParams& p, size_t n, size_t D) {
  if (n < 2 || n > IsomapModel::kMaxTrainingRows) return corrupt("n=" + std::to_string(n) + " out of range");
  if (D == 0 || D > (size_t{1} << 20)) return corrupt("input_dims=" + std::to_string(D) + " out of range");
  if (p.n_neighbors < 1 || static_cast<size_t>(p.n_neighbors) >= n)
    return corrupt("n_neighbors=" + std::to_string(p.n_neighbors) + " out of range");
  if (p.dims < 1 || static_cast<size_t>(p.dims) >= n || static_cast<size_t>(p.dims) > IsomapModel::kMaxDims)
    return corrupt("dims=" + std::to_string(p.dims) + " out of range");
  if (p.threads < 0) return Status::InvalidArgument("isomap model: threads must be >= 0");
  return Status::OK();
}

Status check_geodesic(std::span<const float> g, size_t n) {
  for (size_t i = 0; i < n; ++i) {
    if (g[i * n + i] != 0.0f) return corrupt("geodesic diagonal not zero at row " + std::to_string(i));
    for (size_t j = i + 1; j < n; ++j) {
      float a = g[i * n + j];
      if (!(a >= 0.0f) || a != g[j * n + i])
        return corrupt("geodesic negative or asymmetric at (" + std::to_string(i) + ", " + std::to_string(j) + ")");
    }
  }
  return Status::OK();
}

Status check_spectrum(std::span<const double> values, std::span<const double> vectors, size_t n, size_t d) {
  for (size_t c = 0; c < d; ++c) {
    if (!(values[c] > 0)) return corrupt("eigenvalue " + std::to_string(c) + " not positive");
    if (c > 0 && values[c] > values[c - 1]) return corrupt("eigenvalues not descending");
  }
  for (size_t a = 0; a < d; ++a)
    for (size_t b = a; b < d; ++b) {
      double dot = 0;
      for (size_t i = 0; i < n; ++i) dot += vectors[i * d + a] * vectors[i * d + b];
      if (std::abs(dot - (a == b ? 1.0 : 0.0)) > 1e-6)
        return corrupt("eigenvectors not orthonormal (columns " + std::to_string(a) + ", " + std::to_string(b) + ")");
    }
  return Status::OK();
}

Status check_derived(std::span<const float> geodesic, std::span<const double> values,
                     std::span<const double> vectors, std::span<const double> c, std::span<const float> e,
                     size_t n, size_t d) {
  std::vector<double> expected = column_mean_squares(geodesic.data(), n, 1);
  for (size_t i = 0; i < n; ++i)
    if (std::abs(expected[i] - c[i]) > 1e-9 * std::max(1.0, std::abs(expected[i])))
      return corrupt("column_mean_sq disagrees with geodesic at " + std::to_string(i));
  for (size_t i = 0; i < n; ++i)
    for (size_t k = 0; k < d; ++k) {
      double want = std::sqrt(values[k]) * vectors[i * d + k];
      if (std::abs(want - e[i * d + k]) > 1e-5 * std::sqrt(values[k]))
        return corrupt("training_embedding disagrees with the eigenpairs at row " + std::to_string(i));
    }
  return Status::OK();
}

}  // namespace

Result<IsomapModel> IsomapModel::from_arrays(const IsomapParams& params, size_t n, size_t input_dims,
                                             std::span<const float> training,
                                             std::span<const float> geodesic,
                                             std::span<const double> eigenvalues,
                                             std::span<const double> eigenvectors,
                                             std::span<const double> column_mean_sq, double knn_radius,
                                             std::span<const float> training_embedding) {
  MOCAPDB_RETURN_IF_ERROR(check_shapes(params, n, input_dims));
  const size_t d = static_cast<size_t>(params.dims);
  MOCAPDB_RETURN_IF_ERROR(check_array(training, n * input_dims, "training"));
  MOCAPDB_RETURN_IF_ERROR(check_array(geodesic, n * n, "geodesic"));
  MOCAPDB_RETURN_IF_ERROR(check_array(eigenvalues, d, "eigenvalues"));
  MOCAPDB_RETURN_IF_ERROR(check_array(eigenvectors, n * d, "eigenvectors"));
  MOCAPDB_RETURN_IF_ERROR(check_array(column_mean_sq, n, "column_mean_sq"));
  MOCAPDB_RETURN_IF_ERROR(check_array(training_embedding, n * d, "training_embedding"));
  if (!std::isfinite(knn_radius) || !(knn_radius > 0)) return corrupt("knn_radius not positive and finite");
  MOCAPDB_RETURN_IF_ERROR(check_geodesic(geodesic, n));
  MOCAPDB_RETURN_IF_ERROR(check_spectrum(eigenvalues, eigenvectors, n, d));
  MOCAPDB_RETURN_IF_ERROR(check_derived(geodesic, eigenvalues, eigenvectors, column_mean_sq, training_embedding, n, d));

  IsomapModel model;
  model.params_ = params;
  model.n_ = n;
  model.input_dims_ = input_dims;
  model.training_.assign(training.begin(), training.end());
  model.geodesic_.assign(geodesic.begin(), geodesic.end());
  model.eigenvalues_.assign(eigenvalues.begin(), eigenvalues.end());
  model.eigenvectors_.assign(eigenvectors.begin(), eigenvectors.end());
  model.column_mean_sq_.assign(column_mean_sq.begin(), column_mean_sq.end());
  model.knn_radius_ = knn_radius;
  model.training_embedding_.assign(training_embedding.begin(), training_embedding.end());
  model.finish();
  return model;
}

}  // namespace mocapdb::embed
