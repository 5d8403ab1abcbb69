#include "engine/embed/pca.h"

#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <string>

namespace mocapdb::embed {
namespace {

using RowMatrixD = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

Status check_rows(const float* X, size_t m, size_t D, const char* what) {
  for (size_t r = 0; r < m; ++r)
    for (size_t c = 0; c < D; ++c)
      if (!std::isfinite(X[r * D + c]))
        return Status::InvalidArgument(std::string(what) + ": non-finite value at row " + std::to_string(r) +
                                       ", column " + std::to_string(c));
  return Status::OK();
}

}  // namespace

Result<PcaModel> PcaModel::train(const float* X, size_t n, size_t D, int dims) {
  if (n < 2) return Status::InvalidArgument("pca: need at least 2 rows, got " + std::to_string(n));
  if (D == 0 || X == nullptr) return Status::InvalidArgument("pca: empty training matrix");
  if (dims < 1 || static_cast<size_t>(dims) > std::min(D, n - 1))
    return Status::InvalidArgument("pca: dims=" + std::to_string(dims) + " must be in [1, min(D, n-1)] = [1, " +
                                   std::to_string(std::min(D, n - 1)) + "]");
  MOCAPDB_RETURN_IF_ERROR(check_rows(X, n, D, "pca training"));
  const auto rows = static_cast<Eigen::Index>(n), cols = static_cast<Eigen::Index>(D);
  RowMatrixD centred = Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
                           X, rows, cols).cast<double>();
  Eigen::RowVectorXd mean = centred.colwise().mean();
  centred.rowwise() -= mean;
  Eigen::MatrixXd cov = (centred.transpose() * centred) / static_cast<double>(n - 1);
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> solver(cov);
  if (solver.info() != Eigen::Success) return Status::Aborted("pca: eigensolver failed");

  PcaModel model;
  model.input_dims_ = D;
  model.dims_ = static_cast<size_t>(dims);
  model.mean_.assign(mean.data(), mean.data() + D);
  const double top = std::max(solver.eigenvalues()(cols - 1), 0.0);
  for (size_t k = 0; k < model.dims_; ++k) {
    const Eigen::Index col = cols - 1 - static_cast<Eigen::Index>(k);  // ascending order
    double variance = solver.eigenvalues()(col);
    if (!(variance > 1e-12 * top) || !(variance > 0))
      return Status::InvalidArgument("pca: dims=" + std::to_string(dims) + " exceeds the " + std::to_string(k) +
                                     " directions with non-zero variance");
    Eigen::VectorXd axis = solver.eigenvectors().col(col);
    Eigen::Index arg;
    axis.cwiseAbs().maxCoeff(&arg);
    if (axis(arg) < 0) axis = -axis;
    model.components_.insert(model.components_.end(), axis.data(), axis.data() + D);
    model.variances_.push_back(variance);
  }
  // Discarded variance = total - kept (sum of the remaining eigenvalues,
  // clamped: rounding can make tiny ones negative).
  double discarded = 0;
  for (Eigen::Index col = 0; col < cols - static_cast<Eigen::Index>(model.dims_); ++col)
    discarded += std::max(solver.eigenvalues()(col), 0.0);
  model.residual_rms_ = std::sqrt(discarded);
  return model;
}

Result<PcaModel> PcaModel::from_arrays(size_t input_dims, int dims, std::span<const double> mean,
                                       std::span<const double> components, std::span<const double> variances,
                                       double residual_rms) {
  auto corrupt = [](const std::string& what) { return Status::Corruption("pca model: " + what); };
  if (input_dims == 0 || input_dims > (size_t{1} << 20)) return corrupt("input_dims out of range");
  if (dims < 1 || static_cast<size_t>(dims) > input_dims) return corrupt("dims out of range");
  const size_t d = static_cast<size_t>(dims);
  if (mean.size() != input_dims || components.size() != d * input_dims || variances.size() != d)
    return corrupt("array sizes do not match input_dims=" + std::to_string(input_dims) + ", dims=" + std::to_string(d));
  for (auto span : {mean, components, variances})
    for (double v : span)
      if (!std::isfinite(v)) return corrupt("non-finite value");
  if (!(residual_rms >= 0) || !std::isfinite(residual_rms)) return corrupt("residual_rms not finite and >= 0");
  for (size_t k = 0; k < d; ++k) {
    if (!(variances[k] > 0) || (k > 0 && variances[k] > variances[k - 1])) return corrupt("variances not positive and descending");
    for (size_t l = k; l < d; ++l) {
      double dot = 0;
      for (size_t c = 0; c < input_dims; ++c) dot += components[k * input_dims + c] * components[l * input_dims + c];
      if (std::abs(dot - (k == l ? 1.0 : 0.0)) > 1e-6) return corrupt("components not orthonormal");
    }
  }
  PcaModel model;
  model.input_dims_ = input_dims;
  model.dims_ = d;
  model.mean_.assign(mean.begin(), mean.end());
  model.components_.assign(components.begin(), components.end());
  model.variances_.assign(variances.begin(), variances.end());
  model.residual_rms_ = residual_rms;
  return model;
}

Status PcaModel::extend(const float* X, size_t m, float* out, float* residual) const {
  if (m == 0) return Status::OK();
  if (X == nullptr || out == nullptr) return Status::InvalidArgument("pca extend: null input or output");
  MOCAPDB_RETURN_IF_ERROR(check_rows(X, m, input_dims_, "pca extend"));
  const auto D = static_cast<Eigen::Index>(input_dims_), d = static_cast<Eigen::Index>(dims_);
  Eigen::Map<const RowMatrixD> w(components_.data(), d, D);
  Eigen::Map<const Eigen::RowVectorXd> mu(mean_.data(), D);
  constexpr size_t kBlock = 256;
  RowMatrixD block, projected;
  for (size_t r0 = 0; r0 < m; r0 += kBlock) {
    const auto mb = static_cast<Eigen::Index>(std::min(kBlock, m - r0));
    block = Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
                X + r0 * input_dims_, mb, D).cast<double>();
    block.rowwise() -= mu;
    Eigen::Map<Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> dst(out + r0 * dims_, mb, d);
    projected = block * w.transpose();
    dst = projected.cast<float>();
    if (residual != nullptr) {
      // ||c - W^T W c||^2 = ||c||^2 - ||W c||^2 (rows of W orthonormal).
      for (Eigen::Index r = 0; r < mb; ++r) {
        const double left = std::max(block.row(r).squaredNorm() - projected.row(r).squaredNorm(), 0.0);
        residual[r0 + static_cast<size_t>(r)] =
            residual_rms_ > 0 ? static_cast<float>(std::sqrt(left) / residual_rms_) : 0.f;
      }
    }
  }
  return Status::OK();
}

}  // namespace mocapdb::embed
