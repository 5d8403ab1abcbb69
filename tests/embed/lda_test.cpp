#include <doctest/doctest.h>

#include <cmath>
#include <random>
#include <vector>

#include "engine/embed/lda.h"

using mocapdb::embed::LdaAccumulator;
using mocapdb::embed::LdaModel;

namespace {

// Three classes in 4-D: their means differ along axis 0 only (by 1), while
// axis 1 carries large class-independent variance (std 10) — PCA would pick
// axis 1; LDA must pick axis 0.
std::vector<float> class_rows(int label, std::size_t n, std::mt19937& rng) {
  std::normal_distribution<double> normal;
  std::vector<float> rows(n * 4);
  for (std::size_t i = 0; i < n; ++i) {
    rows[i * 4 + 0] = static_cast<float>(label + 0.1 * normal(rng));
    rows[i * 4 + 1] = static_cast<float>(10 * normal(rng));
    rows[i * 4 + 2] = static_cast<float>(normal(rng));
    rows[i * 4 + 3] = static_cast<float>(0.5 * normal(rng) + 3);
  }
  return rows;
}

}  // namespace

TEST_CASE("LDA finds the class axis, not the high-variance one, and projects with within-class variance ~1") {
  std::mt19937 rng(3);
  LdaAccumulator acc(4);
  std::vector<std::vector<float>> rows;
  for (int c = 0; c < 3; ++c) {
    rows.push_back(class_rows(c, 400, rng));
    REQUIRE(acc.add(rows.back().data(), 400, static_cast<std::uint32_t>(10 + c)).ok());
  }
  CHECK(acc.rows() == 1200);
  CHECK(acc.classes() == 3);
  auto m = LdaModel::fit(acc, 5, 1e-9, 2.0f);
  REQUIRE(m.ok());
  CHECK(m->dims() == 2);  // classes - 1
  CHECK(m->eigenvalues()[0] >= m->eigenvalues()[1]);
  const auto w = m->directions();
  // The leading direction is axis 0 (normalised to w^T Sw w = 1, Sw's axis-0 variance 0.01).
  CHECK(std::abs(w[0]) == doctest::Approx(10.0).epsilon(0.05));
  CHECK(std::abs(w[1]) < 0.05);
  CHECK(w[0] > 0);  // sign convention: the largest-magnitude entry positive
  // Projected class means are ~weight * 10 apart, the within-class spread ~weight.
  std::vector<double> mean(3), var(3);
  for (int c = 0; c < 3; ++c) {
    std::vector<float> out(400 * 3, -1.f);
    REQUIRE(m->project(rows[c].data(), 400, out.data(), 3).ok());
    for (std::size_t i = 0; i < 400; ++i) mean[c] += out[i * 3] / 400.0;
    for (std::size_t i = 0; i < 400; ++i) var[c] += (out[i * 3] - mean[c]) * (out[i * 3] - mean[c]) / 400.0;
    CHECK(out[2] == -1.f);  // the stride leaves other slots alone
  }
  CHECK(std::abs(mean[1] - mean[0]) == doctest::Approx(20.0).epsilon(0.05));
  CHECK(std::abs(mean[2] - mean[1]) == doctest::Approx(20.0).epsilon(0.05));
  for (double v : var) CHECK(std::sqrt(v) == doctest::Approx(2.0).epsilon(0.1));

  // Stored and reloaded, it projects identically.
  auto copy = LdaModel::from_arrays(4, 2, m->mean(), m->directions(), m->eigenvalues(), m->weight());
  REQUIRE(copy.ok());
  std::vector<float> a(400 * 2), b(400 * 2);
  REQUIRE(m->project(rows[0].data(), 400, a.data(), 2).ok());
  REQUIRE(copy->project(rows[0].data(), 400, b.data(), 2).ok());
  CHECK(a == b);
}

TEST_CASE("LDA: the accumulator's order and blocking do not change the model") {
  std::mt19937 rng(5);
  auto r0 = class_rows(0, 300, rng), r1 = class_rows(1, 300, rng);
  LdaAccumulator whole(4), pieces(4);
  REQUIRE(whole.add(r0.data(), 300, 0).ok());
  REQUIRE(whole.add(r1.data(), 300, 1).ok());
  for (std::size_t i = 0; i < 300; i += 100) REQUIRE(pieces.add(r1.data() + i * 4, 100, 1).ok());
  for (std::size_t i = 0; i < 300; i += 7) REQUIRE(pieces.add(r0.data() + i * 4, std::min<std::size_t>(7, 300 - i), 0).ok());
  auto a = LdaModel::fit(whole, 1, 0.01, 1.0f), b = LdaModel::fit(pieces, 1, 0.01, 1.0f);
  REQUIRE(a.ok());
  REQUIRE(b.ok());
  for (std::size_t k = 0; k < 4; ++k) CHECK(a->directions()[k] == doctest::Approx(b->directions()[k]).epsilon(1e-9));
}

TEST_CASE("LDA: regularisation shrinks towards the plain variance (no division by a vanishing direction)") {
  // Axis 2 is constant within each class but differs between classes: without
  // regularisation it is a perfect (infinitely confident) discriminant.
  LdaAccumulator acc(3);
  std::mt19937 rng(7);
  std::normal_distribution<double> normal;
  for (std::uint32_t c = 0; c < 2; ++c) {
    std::vector<float> rows(200 * 3);
    for (std::size_t i = 0; i < 200; ++i) {
      rows[i * 3] = static_cast<float>(normal(rng) + 2.0 * c);
      rows[i * 3 + 1] = static_cast<float>(normal(rng));
      rows[i * 3 + 2] = static_cast<float>(c);
    }
    REQUIRE(acc.add(rows.data(), 200, c).ok());
  }
  // w^T (Sw + eps I) w = 1 bounds |w| by 1 / sqrt(eps), eps = reg * trace(Sw) / D
  // (trace(Sw) ~ 2: axes 0 and 1 have within-class variance 1, axis 2 none).
  auto norm = [](const LdaModel& m) {
    double s = 0;
    for (double x : m.directions()) s += x * x;
    return std::sqrt(s);
  };
  auto m = LdaModel::fit(acc, 1, 0.1, 1.0f);
  REQUIRE(m.ok());
  for (double x : m->directions()) CHECK(std::isfinite(x));
  CHECK(std::abs(m->directions()[2]) > std::abs(m->directions()[1]));
  const double eps = 0.1 * 2.0 / 3.0;
  CHECK(norm(*m) <= 1.05 / std::sqrt(eps));
  // Barely regularised, axis 2 (no within-class spread) dominates with a huge weight.
  auto sharp = LdaModel::fit(acc, 1, 1e-8, 1.0f);
  REQUIRE(sharp.ok());
  CHECK(norm(*sharp) > 100 * norm(*m));
  CHECK(std::abs(sharp->directions()[2]) > 0.99 * norm(*sharp));
  // Unregularised it would divide by zero: refused.
  CHECK(LdaModel::fit(acc, 1, 0.0, 1.0f).status().IsInvalidArgument());
}

TEST_CASE("LDA errors: too few classes, bad parameters, non-finite rows, corrupt arrays") {
  LdaAccumulator acc(2);
  const float one[] = {1, 2, 3, 4};
  REQUIRE(acc.add(one, 2, 0).ok());
  CHECK(LdaModel::fit(acc, 1, 0.01, 1.0f).status().code() == mocapdb::Status::Code::kFailedPrecondition);  // one class
  REQUIRE(acc.add(one, 2, 1).ok());
  CHECK(LdaModel::fit(acc, 0, 0.01, 1.0f).status().IsInvalidArgument());
  CHECK(LdaModel::fit(acc, 1, -1, 1.0f).status().IsInvalidArgument());
  CHECK(LdaModel::fit(acc, 1, 0.01, 0.0f).status().IsInvalidArgument());
  CHECK(LdaModel::fit(acc, 1, 0.01, 2e6f).status().IsInvalidArgument());
  CHECK(LdaModel::fit(acc, 1, 0.01, NAN).status().IsInvalidArgument());
  const float bad[] = {1, NAN};
  CHECK(acc.add(bad, 1, 0).IsInvalidArgument());
  CHECK(acc.rows() == 4);  // nothing added
  CHECK(acc.add(nullptr, 1, 0).IsInvalidArgument());

  const std::vector<double> mean = {0, 0}, dir = {1, 0}, eig = {2};
  CHECK(LdaModel::from_arrays(2, 1, mean, dir, eig, 1.0f).ok());
  CHECK(LdaModel::from_arrays(2, 2, mean, dir, eig, 1.0f).status().IsCorruption());
  CHECK(LdaModel::from_arrays(2, 1, mean, dir, eig, -1.0f).status().IsCorruption());
  CHECK(LdaModel::from_arrays(2, 1, mean, dir, eig, 1e30f).status().IsCorruption());
  CHECK(LdaModel::from_arrays(2, 1, mean, std::vector<double>{NAN, 0}, eig, 1.0f).status().IsCorruption());
  CHECK(LdaModel::from_arrays(2, 1, mean, dir, std::vector<double>{-1}, 1.0f).status().IsCorruption());
  CHECK(LdaModel::from_arrays(2, 2, mean, std::vector<double>{1, 0, 0, 1}, std::vector<double>{1, 2}, 1.0f).status().IsCorruption());
  auto m = LdaModel::from_arrays(2, 1, mean, dir, eig, 1.0f);
  float out[1];
  CHECK(m->project(nullptr, 1, out, 1).IsInvalidArgument());
  CHECK(m->project(one, 1, out, 0).IsInvalidArgument());
}
