#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "engine/embed/pca.h"

using mocapdb::embed::PcaModel;

TEST_CASE("PCA recovers a planar subspace and extends rows onto it") {
  // Rows = a * u + b * w + offset (+ tiny noise), u, w orthonormal in 6-D.
  const size_t n = 500, D = 6;
  std::mt19937 rng(2);
  std::normal_distribution<double> normal;
  const double u[D] = {0.5, 0.5, 0.5, 0.5, 0, 0};
  const double w[D] = {0, 0, 0, 0, 0.6, 0.8};
  std::vector<float> x(n * D);
  std::vector<double> a(n), b(n);
  for (size_t i = 0; i < n; ++i) {
    a[i] = 5 * normal(rng);
    b[i] = 1 * normal(rng);
    for (size_t c = 0; c < D; ++c) x[i * D + c] = static_cast<float>(a[i] * u[c] + b[i] * w[c] + 3 + 1e-4 * normal(rng));
  }
  auto model = PcaModel::train(x.data(), n, D, 2);
  REQUIRE(model.ok());
  CHECK(model->variances()[0] > model->variances()[1]);
  // u and w lie in the span of the two components (the axes inside the
  // plane depend on the sample's correlation of a and b).
  auto comp = model->components();
  for (const double* axis : {u, w}) {
    double p0 = 0, p1 = 0;
    for (size_t c = 0; c < D; ++c) {
      p0 += comp[c] * axis[c];
      p1 += comp[D + c] * axis[c];
    }
    CHECK(p0 * p0 + p1 * p1 == doctest::Approx(1.0).epsilon(1e-6));
  }
  // Rows are reconstructed from their coordinates up to the noise.
  std::vector<float> out(n * 2);
  REQUIRE(model->extend(x.data(), n, out.data()).ok());
  double worst = 0;
  for (size_t i = 0; i < n; ++i)
    for (size_t c = 0; c < D; ++c) {
      double back = model->mean()[c] + out[i * 2] * comp[c] + out[i * 2 + 1] * comp[D + c];
      worst = std::max(worst, std::abs(back - x[i * D + c]));
    }
  CHECK(worst < 1e-3);

  auto copy = PcaModel::from_arrays(D, 2, model->mean(), model->components(), model->variances());
  REQUIRE(copy.ok());
  std::vector<float> out2(n * 2);
  REQUIRE(copy->extend(x.data(), n, out2.data()).ok());
  CHECK(out == out2);
}

TEST_CASE("PCA errors: bad dims, rank, non-finite input, corrupt arrays") {
  std::vector<float> x = {0, 0, 1, 1, 2, 2, 3, 3};  // rank 1 in 2-D
  CHECK(PcaModel::train(x.data(), 4, 2, 0).status().IsInvalidArgument());
  CHECK(PcaModel::train(x.data(), 4, 2, 3).status().IsInvalidArgument());
  CHECK(PcaModel::train(x.data(), 1, 2, 1).status().IsInvalidArgument());
  CHECK(PcaModel::train(x.data(), 4, 2, 2).status().IsInvalidArgument());  // second direction has no variance
  auto model = PcaModel::train(x.data(), 4, 2, 1);
  REQUIRE(model.ok());
  x[3] = NAN;
  CHECK(PcaModel::train(x.data(), 4, 2, 1).status().IsInvalidArgument());
  float out[4];
  CHECK(model->extend(x.data(), 2, out).IsInvalidArgument());
  std::vector<double> mean(model->mean().begin(), model->mean().end());
  std::vector<double> comp(model->components().begin(), model->components().end());
  std::vector<double> var(model->variances().begin(), model->variances().end());
  CHECK(PcaModel::from_arrays(2, 1, mean, comp, var).ok());
  CHECK(PcaModel::from_arrays(3, 1, mean, comp, var).status().IsCorruption());
  comp[0] *= 2;
  CHECK(PcaModel::from_arrays(2, 1, mean, comp, var).status().IsCorruption());
  comp[0] /= 2;
  var[0] = -1;
  CHECK(PcaModel::from_arrays(2, 1, mean, comp, var).status().IsCorruption());
}
