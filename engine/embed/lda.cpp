#include "engine/embed/lda.h"

#include <Eigen/Core>
#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <string>

namespace mocapdb::embed {
namespace {

using MatrixD = Eigen::MatrixXd;
using RowMatrixF = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

}  // namespace

LdaAccumulator::LdaAccumulator(std::size_t input_dims) : dims_(input_dims), scatter_(input_dims * input_dims, 0.0) {}

Status LdaAccumulator::add(const float* rows, std::size_t n, std::uint32_t label) {
  if (n == 0) return Status::OK();
  if (!rows) return Status::InvalidArgument("lda: null rows");
  for (std::size_t i = 0; i < n * dims_; ++i)
    if (!std::isfinite(rows[i])) return Status::InvalidArgument("lda: non-finite value in row " + std::to_string(i / dims_));
  const auto D = static_cast<Eigen::Index>(dims_);
  const MatrixD x = Eigen::Map<const RowMatrixF>(rows, static_cast<Eigen::Index>(n), D).cast<double>();
  Eigen::Map<MatrixD> s(scatter_.data(), D, D);
  s.selfadjointView<Eigen::Lower>().rankUpdate(x.transpose());  // one GEMM-like update per block, not per row
  auto& c = classes_[label];
  if (c.sum.empty()) c.sum.assign(dims_, 0.0);
  Eigen::Map<Eigen::VectorXd>(c.sum.data(), D) += x.colwise().sum().transpose();
  c.count += static_cast<double>(n);
  rows_ += n;
  return Status::OK();
}

Result<LdaModel> LdaModel::fit(const LdaAccumulator& acc, int dims, double regularization, float weight) {
  if (dims < 1) return Status::InvalidArgument("lda: dims must be at least 1");
  if (!(regularization > 0) || !std::isfinite(regularization))
    return Status::InvalidArgument("lda: regularization must be > 0");
  if (!(weight > 0 && weight <= kMaxWeight)) return Status::InvalidArgument("lda: weight must be in (0, 1e6]");
  if (acc.classes() < 2)
    return Status::FailedPrecondition("lda: needs at least 2 classes, got " + std::to_string(acc.classes()));
  if (acc.rows() <= acc.classes()) return Status::FailedPrecondition("lda: needs more rows than classes");
  const auto D = static_cast<Eigen::Index>(acc.input_dims());
  const double n = static_cast<double>(acc.rows());
  MatrixD total = Eigen::Map<const MatrixD>(acc.scatter_.data(), D, D);
  total = total.selfadjointView<Eigen::Lower>();
  total /= n;
  Eigen::VectorXd mu = Eigen::VectorXd::Zero(D);
  MatrixD class_means = MatrixD::Zero(D, D);  // sum_c (n_c / n) mu_c mu_c^T
  for (const auto& [label, c] : acc.classes_) {
    const Eigen::VectorXd mc = Eigen::Map<const Eigen::VectorXd>(c.sum.data(), D) / c.count;
    class_means.noalias() += (c.count / n) * mc * mc.transpose();
    mu += (c.count / n) * mc;
  }
  MatrixD within = total - class_means;
  MatrixD between = class_means - mu * mu.transpose();
  within = (within + within.transpose()) / 2;
  between = (between + between.transpose()) / 2;
  const double trace = within.trace();
  if (!(trace > 1e-12)) return Status::FailedPrecondition("lda: the rows have no within-class variance");
  within.diagonal().array() += regularization * trace / static_cast<double>(D);
  // The solver does not report a failed Cholesky factor of `within`: check
  // it here (a regularised scatter is definite unless the values are extreme).
  if (Eigen::LLT<MatrixD>(within).info() != Eigen::Success)
    return Status::FailedPrecondition("lda: the within-class scatter is not positive definite");
  Eigen::GeneralizedSelfAdjointEigenSolver<MatrixD> es(between, within);
  if (es.info() != Eigen::Success) return Status::FailedPrecondition("lda: the eigen solver did not converge");
  const auto keep = std::min({static_cast<Eigen::Index>(dims), static_cast<Eigen::Index>(acc.classes()) - 1, D});
  LdaModel m;
  m.input_dims_ = acc.input_dims();
  m.dims_ = static_cast<std::size_t>(keep);
  m.weight_ = weight;
  m.mean_.assign(mu.data(), mu.data() + D);
  m.directions_.resize(m.dims_ * m.input_dims_);
  for (Eigen::Index j = 0; j < keep; ++j) {
    Eigen::VectorXd w = es.eigenvectors().col(D - 1 - j);
    Eigen::Index arg = 0;
    w.cwiseAbs().maxCoeff(&arg);
    if (w(arg) < 0) w = -w;  // deterministic sign: the largest-magnitude entry positive
    std::copy(w.data(), w.data() + D, m.directions_.begin() + j * D);
    m.eigenvalues_.push_back(std::max(0.0, es.eigenvalues()(D - 1 - j)));
    if (!std::isfinite(es.eigenvalues()(D - 1 - j))) return Status::FailedPrecondition("lda: non-finite eigenvalue");
  }
  for (double x : m.directions_)
    if (!std::isfinite(x)) return Status::FailedPrecondition("lda: non-finite direction");
  return m;
}

Result<LdaModel> LdaModel::from_arrays(std::size_t input_dims, int dims, std::span<const double> mean,
                                       std::span<const double> directions, std::span<const double> eigenvalues,
                                       float weight) {
  auto bad = [](const std::string& what) { return Status::Corruption("lda model: " + what); };
  if (input_dims == 0 || dims < 1 || static_cast<std::size_t>(dims) > input_dims) return bad("dims");
  const auto d = static_cast<std::size_t>(dims);
  if (mean.size() != input_dims || directions.size() != d * input_dims || eigenvalues.size() != d)
    return bad("array sizes");
  if (!(weight > 0 && weight <= kMaxWeight)) return bad("weight");
  for (double x : mean)
    if (!std::isfinite(x)) return bad("non-finite mean");
  for (double x : directions)
    if (!std::isfinite(x)) return bad("non-finite direction");
  for (std::size_t j = 0; j < d; ++j)
    if (!(eigenvalues[j] >= 0) || !std::isfinite(eigenvalues[j]) || (j > 0 && eigenvalues[j] > eigenvalues[j - 1]))
      return bad("eigenvalues not finite, non-negative and descending");
  LdaModel m;
  m.input_dims_ = input_dims;
  m.dims_ = d;
  m.weight_ = weight;
  m.mean_.assign(mean.begin(), mean.end());
  m.directions_.assign(directions.begin(), directions.end());
  m.eigenvalues_.assign(eigenvalues.begin(), eigenvalues.end());
  return m;
}

Status LdaModel::project(const float* X, std::size_t m, float* out, std::size_t out_stride) const {
  if (m == 0) return Status::OK();
  if (!X || !out) return Status::InvalidArgument("lda: null pointer");
  if (out_stride < dims_) return Status::InvalidArgument("lda: output stride below dims");
  const std::size_t D = input_dims_;
  for (std::size_t t = 0; t < m; ++t) {
    const float* x = X + t * D;
    for (std::size_t j = 0; j < dims_; ++j) {
      const double* w = directions_.data() + j * D;
      double acc = 0;
      for (std::size_t k = 0; k < D; ++k) acc += w[k] * (double{x[k]} - mean_[k]);
      out[t * out_stride + j] = static_cast<float>(weight_ * acc);
    }
  }
  return Status::OK();
}

}  // namespace mocapdb::embed
