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

TEST_CASE("PCA residual: ~1 on training-like rows, large off the subspace, survives from_arrays") {
  // A 2-D plane with small isotropic noise in 5-D: the residual is that noise.
  const size_t n = 2000, D = 5;
  std::mt19937 rng(4);
  std::normal_distribution<double> normal;
  auto row = [&](double off_plane) {
    std::vector<float> r(D);
    const double a = 3 * normal(rng), b = 2 * normal(rng);
    r[0] = static_cast<float>(a);
    r[1] = static_cast<float>(b);
    for (size_t c = 2; c < D; ++c) r[c] = static_cast<float>(0.1 * normal(rng) + off_plane);
    return r;
  };
  std::vector<float> train;
  for (size_t i = 0; i < n; ++i) {
    auto r = row(0);
    train.insert(train.end(), r.begin(), r.end());
  }
  auto model = PcaModel::train(train.data(), n, D, 2);
  REQUIRE(model.ok());
  CHECK(model->residual_rms() == doctest::Approx(std::sqrt(3 * 0.01)).epsilon(0.1));
  std::vector<float> out(n * 2), residual(n);
  REQUIRE(model->extend(train.data(), n, out.data(), residual.data()).ok());
  double ms = 0;
  for (float r : residual) ms += static_cast<double>(r) * r / n;
  CHECK(ms == doctest::Approx(1.0).epsilon(0.02));  // RMS over the training rows is 1 by construction
  // Rows 2 units off the plane: far above 1.
  std::vector<float> far;
  for (int i = 0; i < 50; ++i) {
    auto r = row(2.0);
    far.insert(far.end(), r.begin(), r.end());
  }
  std::vector<float> far_out(100), far_res(50);
  REQUIRE(model->extend(far.data(), 50, far_out.data(), far_res.data()).ok());
  CHECK(*std::min_element(far_res.begin(), far_res.end()) > 10);
  // Stored and reloaded: the same residuals; unknown (0) gives zeros.
  auto copy = PcaModel::from_arrays(D, 2, model->mean(), model->components(), model->variances(), model->residual_rms());
  REQUIRE(copy.ok());
  std::vector<float> again(50);
  REQUIRE(copy->extend(far.data(), 50, far_out.data(), again.data()).ok());
  CHECK(again == far_res);
  auto old = PcaModel::from_arrays(D, 2, model->mean(), model->components(), model->variances());
  REQUIRE(old.ok());
  REQUIRE(old->extend(far.data(), 50, far_out.data(), again.data()).ok());
  CHECK(*std::max_element(again.begin(), again.end()) == 0.f);
  CHECK(PcaModel::from_arrays(D, 2, model->mean(), model->components(), model->variances(), -1).status().IsCorruption());
}
