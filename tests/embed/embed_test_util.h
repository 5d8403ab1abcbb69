// Generators and statistics shared by the embed tests.
#pragma once

#include <Eigen/Core>
#include <Eigen/SVD>
#include <cmath>
#include <cstdint>
#include <numbers>
#include <random>
#include <vector>

namespace mocapdb::embed::testing {

// The classical swiss roll: t in [1.5 pi, 4.5 pi], height in [0, 21];
// x = t cos t, y = height, z = t sin t. Intrinsic coordinates: arc length
// along the spiral and height.
struct SwissRoll {
  std::vector<float> points;     // n x 3
  std::vector<double> arc;       // n
  std::vector<double> height;    // n
};

inline double spiral_arc_length(double t) { return 0.5 * (t * std::sqrt(1 + t * t) + std::asinh(t)); }

inline SwissRoll make_swiss_roll(size_t n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  SwissRoll roll;
  for (size_t i = 0; i < n; ++i) {
    double t = 1.5 * std::numbers::pi * (1 + 2 * unit(rng));
    double h = 21 * unit(rng);
    roll.points.insert(roll.points.end(), {static_cast<float>(t * std::cos(t)), static_cast<float>(h),
                                           static_cast<float>(t * std::sin(t))});
    roll.arc.push_back(spiral_arc_length(t));
    roll.height.push_back(h);
  }
  return roll;
}

inline std::vector<float> gaussian_blob(size_t n, size_t dims, float centre, float sigma, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> normal(0.0f, sigma);
  std::vector<float> out(n * dims);
  for (size_t i = 0; i < n * dims; ++i) out[i] = centre + normal(rng);
  return out;
}

inline double pearson(const std::vector<double>& a, const std::vector<double>& b) {
  const double n = static_cast<double>(a.size());
  double ma = 0, mb = 0;
  for (size_t i = 0; i < a.size(); ++i) { ma += a[i]; mb += b[i]; }
  ma /= n; mb /= n;
  double sab = 0, saa = 0, sbb = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    sab += (a[i] - ma) * (b[i] - mb);
    saa += (a[i] - ma) * (a[i] - ma);
    sbb += (b[i] - mb) * (b[i] - mb);
  }
  return sab / std::sqrt(saa * sbb);
}

// Least-squares affine fit of `target` from the embedding's columns; returns
// the fitted values (alignment by any linear map, as the axes may be rotated).
inline std::vector<double> affine_fit(const std::vector<float>& embedding, size_t d,
                                      const std::vector<double>& target) {
  const auto n = static_cast<Eigen::Index>(target.size());
  Eigen::MatrixXd a(n, static_cast<Eigen::Index>(d) + 1);
  Eigen::VectorXd y(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    for (size_t c = 0; c < d; ++c) a(i, static_cast<Eigen::Index>(c)) = embedding[static_cast<size_t>(i) * d + c];
    a(i, static_cast<Eigen::Index>(d)) = 1.0;
    y(i) = target[static_cast<size_t>(i)];
  }
  Eigen::VectorXd coef = a.colPivHouseholderQr().solve(y);
  Eigen::VectorXd fit = a * coef;
  return std::vector<double>(fit.data(), fit.data() + n);
}

using RowMatrixD = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

inline RowMatrixD to_matrix(const float* p, size_t n, size_t d) {
  return Eigen::Map<const Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
             p, static_cast<Eigen::Index>(n), static_cast<Eigen::Index>(d)).cast<double>();
}

// Orthogonal Procrustes (rotation/reflection + translation, no scaling)
// mapping `from` onto `to`, fitted on the given rows: returns R and the two
// means so that aligned = (x - mean_from) R + mean_to.
struct Procrustes {
  Eigen::MatrixXd rotation;
  Eigen::RowVectorXd mean_from, mean_to;
  RowMatrixD apply(const RowMatrixD& x) const {
    RowMatrixD y = (x.rowwise() - mean_from) * rotation;
    return y.rowwise() + mean_to;
  }
};

inline Procrustes fit_procrustes(const RowMatrixD& from, const RowMatrixD& to) {
  Procrustes p;
  p.mean_from = from.colwise().mean();
  p.mean_to = to.colwise().mean();
  RowMatrixD a = from.rowwise() - p.mean_from, b = to.rowwise() - p.mean_to;
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(a.transpose() * b, Eigen::ComputeFullU | Eigen::ComputeFullV);
  p.rotation = svd.matrixU() * svd.matrixV().transpose();
  return p;
}

// RMS row distance between a and b divided by the RMS spread of b.
inline double relative_rms(const RowMatrixD& a, const RowMatrixD& b) {
  RowMatrixD centred = b.rowwise() - b.colwise().mean();
  return std::sqrt((a - b).squaredNorm() / centred.squaredNorm());
}

}  // namespace mocapdb::embed::testing
