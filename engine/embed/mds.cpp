#include "engine/embed/mds.h"

#include <Eigen/Core>
#include <Spectra/MatOp/DenseSymMatProd.h>
#include <Spectra/SymEigsSolver.h>
#include <algorithm>
#include <cmath>
#include <string>

#include "engine/embed/parallel.h"

namespace mocapdb::embed {
namespace {

// Lower triangle of B = -1/2 J D^2 J: B_ij = -1/2 (D_ij^2 - c_i - c_j + t).
Eigen::MatrixXd centred_kernel(const float* geodesic, size_t n, const std::vector<double>& c,
                               int threads) {
  double t = 0;
  for (double v : c) t += v;
  t /= static_cast<double>(n);
  Eigen::MatrixXd b(static_cast<Eigen::Index>(n), static_cast<Eigen::Index>(n));
  parallel_for(n, 32, threads, [&](size_t begin, size_t end, size_t) {
    for (size_t j = begin; j < end; ++j) {
      const float* row = geodesic + j * n;  // D symmetric: row j is column j
      double* col = b.data() + j * n;
      for (size_t i = j; i < n; ++i) {
        double d = row[i];
        col[i] = -0.5 * (d * d - c[i] - c[j] + t);
      }
    }
  });
  return b;
}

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
  Eigen::MatrixXd b = centred_kernel(geodesic, n, out.column_mean_sq, threads);
  Spectra::DenseSymMatProd<double> op(b);
  const auto nev = static_cast<Eigen::Index>(dims);
  Eigen::Index ncv = std::min<Eigen::Index>(static_cast<Eigen::Index>(n),
                                            std::max<Eigen::Index>(2 * nev + 1, 20));
  Eigen::VectorXd values;
  Eigen::MatrixXd vectors;
  for (int attempt = 0;; ++attempt) {
    Spectra::SymEigsSolver<Spectra::DenseSymMatProd<double>> eigs(op, nev, ncv);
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
