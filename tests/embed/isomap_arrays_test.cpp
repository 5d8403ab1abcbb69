#include <doctest/doctest.h>

#include <cmath>
#include <functional>

#include "embed_test_util.h"
#include "engine/embed/isomap.h"

using mocapdb::Status;
using mocapdb::embed::IsomapModel;
using mocapdb::embed::IsomapParams;
namespace t = mocapdb::embed::testing;

namespace {

struct Arrays {
  IsomapParams params;
  size_t n, D;
  std::vector<float> training, geodesic, embedding;
  std::vector<double> values, vectors, c;
  double radius;

  explicit Arrays(const IsomapModel& m)
      : params(m.params()), n(m.n()), D(m.input_dims()),
        training(m.training().begin(), m.training().end()),
        geodesic(m.geodesic().begin(), m.geodesic().end()),
        embedding(m.training_embedding().begin(), m.training_embedding().end()),
        values(m.eigenvalues().begin(), m.eigenvalues().end()),
        vectors(m.eigenvectors().begin(), m.eigenvectors().end()),
        c(m.column_mean_sq().begin(), m.column_mean_sq().end()), radius(m.knn_radius()) {}

  mocapdb::Result<IsomapModel> build() const {
    return IsomapModel::from_arrays(params, n, D, training, geodesic, values, vectors, c, radius, embedding);
  }
};

IsomapModel trained() {
  auto roll = t::make_swiss_roll(300, 3);
  auto model = IsomapModel::train(roll.points.data(), 300, 3, IsomapParams{8, 3, 2});
  REQUIRE(model.ok());
  return std::move(model).value();
}

}  // namespace

TEST_CASE("from_arrays rebuilds a model that extends identically") {
  IsomapModel model = trained();
  Arrays a(model);
  auto copy = a.build();
  REQUIRE_MESSAGE(copy.ok(), copy.status().ToString());
  CHECK(copy->knn_radius() == model.knn_radius());
  auto roll = t::make_swiss_roll(100, 4);
  std::vector<float> x(100 * 3), y(100 * 3);
  REQUIRE(model.extend(roll.points.data(), 100, x.data()).ok());
  REQUIRE(copy->extend(roll.points.data(), 100, y.data()).ok());
  CHECK(x == y);
}

TEST_CASE("from_arrays rejects wrong shapes, non-finite values and broken invariants") {
  IsomapModel model = trained();
  const std::vector<std::pair<const char*, std::function<void(Arrays&)>>> damage = {
      {"geodesic short", [](Arrays& a) { a.geodesic.pop_back(); }},
      {"training long", [](Arrays& a) { a.training.push_back(0); }},
      {"eigenvalue count", [](Arrays& a) { a.values.pop_back(); }},
      {"n mismatch", [](Arrays& a) { a.n += 1; }},
      {"input dims mismatch", [](Arrays& a) { a.D = 4; }},
      {"dims mismatch", [](Arrays& a) { a.params.dims = 2; }},
      {"k out of range", [](Arrays& a) { a.params.n_neighbors = 0; }},
      {"NaN eigenvector", [](Arrays& a) { a.vectors[17] = std::nan(""); }},
      {"inf training", [](Arrays& a) { a.training[5] = INFINITY; }},
      {"NaN geodesic", [](Arrays& a) { a.geodesic[301] = NAN; }},
      {"asymmetric geodesic", [](Arrays& a) { a.geodesic[1] += 0.5f; }},
      {"non-zero diagonal", [](Arrays& a) { a.geodesic[0] = 1.0f; }},
      {"negative eigenvalue", [](Arrays& a) { a.values[2] = -1.0; }},
      {"unsorted eigenvalues", [](Arrays& a) { std::swap(a.values[0], a.values[1]); }},
      {"eigenvectors not orthonormal", [](Arrays& a) { a.vectors[0] += 0.1; }},
      {"column means inconsistent", [](Arrays& a) { a.c[3] *= 1.01; }},
      {"embedding inconsistent", [](Arrays& a) { a.embedding[4] += 1.0f; }},
      {"radius zero", [](Arrays& a) { a.radius = 0; }},
      {"radius NaN", [](Arrays& a) { a.radius = NAN; }},
  };
  for (const auto& [what, fn] : damage) {
    CAPTURE(what);
    Arrays a(model);
    fn(a);
    Status s = a.build().status();
    CHECK(s.IsCorruption());
  }
}
