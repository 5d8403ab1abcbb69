#include "engine/embed/mds.h"

#include <Eigen/Core>
#include <Spectra/SymEigsSolver.h>
#include <algorithm>
#include <cmath>
#include <string>

#include "engine/embed/parallel.h"

namespace mocapdb::embed {
namespace {

// The centred kernel B = -1/2 J S J (S = D o D, J = I - 11^T/n) as an
// implicit Spectra operator: B x = -1/2 J (S (J x)). One product reads the
// float geodesic matrix once (4 n^2 bytes, parallel over rows) and never
// builds an n x n double matrix. Each row's sum runs in a fixed order, so the
// result does not depend on the thread count.
class CentredKernelOp {
 public:
  using Scalar = double;
  CentredKernelOp(const float* geodesic, size_t n, int threads)
      : d_(geodesic), n_(n), threads_(threads), centred_(n), squared_(n) {}
  Eigen::Index rows() const { return static_cast<Eigen::Index>(n_); }
  Eigen::Index cols() const { return static_cast<Eigen::Index>(n_); }
  size_t products() const { return products_; }

  // y = B x.
  void perform_op(const double* x, double* y) const {
    centre(x, centred_.data());
    parallel_for(n_, 64, threads_, [&](size_t begin, size_t end, size_t) {
      for (size_t i = begin; i < end; ++i) squared_[i] = squared_row_dot(d_ + i * n_, centred_.data(), n_);
    });
    centre(squared_.data(), y);
    for (size_t i = 0; i < n_; ++i) y[i] *= -0.5;
    ++products_;
  }

 private:
  void centre(const double* x, double* out) const {
    double mean = 0;
    for (size_t i = 0; i < n_; ++i) mean += x[i];
    mean /= static_cast<double>(n_);
    for (size_t i = 0; i < n_; ++i) out[i] = x[i] - mean;
  }
  // sum_j row_j^2 x_j in double; four independent partial sums (a fixed
  // order) let the compiler keep two SIMD accumulators busy.
  static double squared_row_dot(const float* row, const double* x, size_t n) {
    double acc[4] = {0, 0, 0, 0};
    size_t j = 0;
    for (; j + 4 <= n; j += 4)
      for (size_t l = 0; l < 4; ++l) {
        const double d = row[j + l];
        acc[l] += d * d * x[j + l];
      }
    for (; j < n; ++j) {
      const double d = row[j];
      acc[0] += d * d * x[j];
    }
    return (acc[0] + acc[1]) + (acc[2] + acc[3]);
  }

  const float* d_;
  size_t n_;
  int threads_;
  mutable std::vector<double> centred_, squared_;
  mutable size_t products_ = 0;
};

void fix_sign(double* column, size_t n, size_t stride) {
  size_t arg = 0;
  for (size_t i = 1; i < n; ++i)
    if (std::abs(column[i * stride]) > std::abs(column[arg * stride])) arg = i;
  if (column[arg * stride] < 0)
    for (size_t i = 0; i < n; ++i) column[i * stride] = -column[i * stride];
}

}  // namespace

std::vector<double> column_mean_squares(const float* geodesic, size_t n, int threads) {
  std::vector<double> c(n);
  parallel_for(n, 64, threads, [&](size_t begin, size_t end, size_t) {
    for (size_t i = begin; i < end; ++i) {
      const float* row = geodesic + i * n;
      double sum = 0;
      for (size_t j = 0; j < n; ++j) sum += static_cast<double>(row[j]) * row[j];
      c[i] = sum / static_cast<double>(n);
    }
  });
  return c;
}

Result<MdsSpectrum> classical_mds(const float* geodesic, size_t n, size_t dims, int threads) {
  MdsSpectrum out;
  out.column_mean_sq = column_mean_squares(geodesic, n, threads);
  CentredKernelOp op(geodesic, n, threads);
  const auto nev = static_cast<Eigen::Index>(dims);
  Eigen::Index ncv = std::min<Eigen::Index>(static_cast<Eigen::Index>(n),
                                            std::max<Eigen::Index>(2 * nev + 1, 20));
  Eigen::VectorXd values;
  Eigen::MatrixXd vectors;
  for (int attempt = 0;; ++attempt) {
    Spectra::SymEigsSolver<CentredKernelOp> eigs(op, nev, ncv);
    eigs.init();
    eigs.compute(Spectra::SortRule::LargestAlge, 2000, 1e-11, Spectra::SortRule::LargestAlge);
    out.matvecs += static_cast<size_t>(eigs.num_operations());
    if (eigs.info() == Spectra::CompInfo::Successful) {
      values = eigs.eigenvalues();
      vectors = eigs.eigenvectors();
      break;
    }
    if (attempt == 1 || ncv == static_cast<Eigen::Index>(n)) {
      return Status::Aborted("isomap: eigensolver did not converge (n=" + std::to_string(n) +
                             ", dims=" + std::to_string(dims) + ")");
    }
    ncv = std::min<Eigen::Index>(static_cast<Eigen::Index>(n), 2 * ncv);
  }
  const double floor = kMinRelativeEigenvalue * std::max(values[0], 0.0);
  size_t positive = 0;
  while (positive < dims && values[static_cast<Eigen::Index>(positive)] > floor &&
         values[static_cast<Eigen::Index>(positive)] > 0)
    ++positive;
  if (positive < dims) {
    return Status::InvalidArgument(
        "isomap: dims=" + std::to_string(dims) + " exceeds the spectrum: only " +
        std::to_string(positive) + " eigenvalues of the centred geodesic kernel are positive");
  }
  out.eigenvalues.assign(values.data(), values.data() + dims);
  out.eigenvectors.resize(n * dims);
  for (size_t k = 0; k < dims; ++k) {
    for (size_t i = 0; i < n; ++i)
      out.eigenvectors[i * dims + k] = vectors(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(k));
    fix_sign(out.eigenvectors.data() + k, n, dims);
  }
  return out;
}

}  // namespace mocapdb::embed
