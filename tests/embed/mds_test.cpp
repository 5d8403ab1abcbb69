#include <doctest/doctest.h>

#include <Eigen/Eigenvalues>
#include <cmath>
#include <cstring>
#include <random>
#include <vector>

#include "embed_test_util.h"
#include "engine/embed/isomap.h"
#include "engine/embed/mds.h"

using mocapdb::embed::classical_mds;
using mocapdb::embed::IsomapModel;
using mocapdb::embed::IsomapParams;

namespace {

// Euclidean distances of random 3-D points plus a non-Euclidean bump (the
// kernel then has negative eigenvalues, as geodesics do), symmetric, zero
// diagonal, float.
std::vector<float> distance_matrix(size_t n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal;
  std::vector<double> p(n * 3);
  for (double& v : p) v = normal(rng) * (1 + (&v - p.data()) % 3);
  std::vector<float> d(n * n, 0.0f);
  for (size_t i = 0; i < n; ++i)
    for (size_t j = i + 1; j < n; ++j) {
      double s = 0;
      for (size_t c = 0; c < 3; ++c) s += std::pow(p[i * 3 + c] - p[j * 3 + c], 2);
      d[i * n + j] = d[j * n + i] = static_cast<float>(std::sqrt(s) * (1 + 0.05 * std::sin(double(i + j))));
    }
  return d;
}

}  // namespace

TEST_CASE("mds: implicit centred kernel gives the dense decomposition's top eigenpairs") {
  const size_t n = 300, dims = 3;
  std::vector<float> d = distance_matrix(n, 11);
  Eigen::MatrixXd b(n, n);
  std::vector<double> c(n, 0.0);
  for (size_t i = 0; i < n; ++i) {
    for (size_t j = 0; j < n; ++j) c[i] += double(d[i * n + j]) * d[i * n + j];
    c[i] /= double(n);
  }
  double t = 0;
  for (double v : c) t += v / double(n);
  for (size_t i = 0; i < n; ++i)
    for (size_t j = 0; j < n; ++j) b(i, j) = -0.5 * (double(d[i * n + j]) * d[i * n + j] - c[i] - c[j] + t);
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> dense(b);
  REQUIRE(dense.eigenvalues()(0) < 0);  // the bump makes it non-Euclidean

  auto got = classical_mds(d.data(), n, dims, 2);
  REQUIRE_MESSAGE(got.ok(), got.status().ToString());
  for (size_t k = 0; k < dims; ++k) {
    const Eigen::Index col = static_cast<Eigen::Index>(n - 1 - k);
    const double want = dense.eigenvalues()(col);
    CHECK(std::abs(got->eigenvalues[k] - want) <= 1e-9 * want);
    double dot = 0;
    for (size_t i = 0; i < n; ++i) dot += got->eigenvectors[i * dims + k] * dense.eigenvectors()(static_cast<Eigen::Index>(i), col);
    CHECK(std::abs(std::abs(dot) - 1) <= 1e-9);
  }
  for (size_t i = 0; i < n; ++i) CHECK(std::abs(got->column_mean_sq[i] - c[i]) <= 1e-12 * c[i]);
}

TEST_CASE("isomap: the trained model is byte-identical for 1, 2 and 5 threads") {
  auto roll = mocapdb::embed::testing::make_swiss_roll(900, 5);
  std::vector<IsomapModel> models;
  for (int threads : {1, 2, 5}) {
    auto m = IsomapModel::train(roll.points.data(), 900, 3, IsomapParams{10, 3, threads});
    REQUIRE_MESSAGE(m.ok(), m.status().ToString());
    models.push_back(std::move(m).value());
  }
  auto same = [](auto a, auto b) {
    return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size_bytes()) == 0;
  };
  for (size_t i = 1; i < models.size(); ++i) {
    CAPTURE(i);
    CHECK(same(models[0].geodesic(), models[i].geodesic()));
    CHECK(same(models[0].eigenvalues(), models[i].eigenvalues()));
    CHECK(same(models[0].eigenvectors(), models[i].eigenvectors()));
    CHECK(same(models[0].column_mean_sq(), models[i].column_mean_sq()));
    CHECK(same(models[0].training_embedding(), models[i].training_embedding()));
    CHECK(models[0].knn_radius() == models[i].knn_radius());
  }
}
