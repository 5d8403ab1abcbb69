#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "embed_test_util.h"
#include "engine/embed/isomap.h"

using mocapdb::Status;
using mocapdb::embed::IsomapModel;
using mocapdb::embed::IsomapParams;
using mocapdb::embed::IsomapTrainInfo;
namespace t = mocapdb::embed::testing;

namespace {

// Max over rows of |extend(x_i) - e(x_i)| / RMS row norm of the embedding.
double exactness_error(const IsomapModel& model) {
  const size_t n = model.n(), d = model.dims();
  std::vector<float> out(n * d);
  std::vector<float> residual(n);
  REQUIRE(model.extend(model.training().data(), n, out.data(), residual.data()).ok());
  auto e = model.training_embedding();
  double rms = 0, worst = 0;
  for (size_t i = 0; i < n * d; ++i) rms += static_cast<double>(e[i]) * e[i];
  rms = std::sqrt(rms / static_cast<double>(n));
  for (size_t i = 0; i < n; ++i) {
    double err = 0;
    for (size_t c = 0; c < d; ++c) err += std::pow(static_cast<double>(out[i * d + c]) - e[i * d + c], 2);
    worst = std::max(worst, std::sqrt(err));
    CHECK(residual[i] == 0.0f);  // a training row is its own nearest neighbour
  }
  return worst / rms;
}

}  // namespace

TEST_CASE("swiss roll: 2-D Isomap recovers arc length and height, extension is exact") {
  auto roll = t::make_swiss_roll(1500, 17);
  IsomapParams params;
  params.n_neighbors = 10;
  params.dims = 2;
  params.threads = 2;
  IsomapTrainInfo info;
  auto model = IsomapModel::train(roll.points.data(), 1500, 3, params, &info);
  REQUIRE_MESSAGE(model.ok(), model.status().ToString());
  CHECK(model->n() == 1500);
  CHECK(info.components == 1);
  std::vector<float> e(model->training_embedding().begin(), model->training_embedding().end());
  double r_arc = t::pearson(t::affine_fit(e, 2, roll.arc), roll.arc);
  double r_height = t::pearson(t::affine_fit(e, 2, roll.height), roll.height);
  MESSAGE("swiss roll Pearson after alignment: arc " << r_arc << ", height " << r_height);
  CHECK(r_arc >= 0.99);
  CHECK(r_height >= 0.99);
  double exact = exactness_error(*model);
  MESSAGE("extension of training rows, max error / RMS norm: " << exact);
  CHECK(exact <= 1e-5);
}

TEST_CASE("swiss roll: held-out points embed where a full retrain puts them") {
  const size_t train_n = 1200, held_n = 300, total = train_n + held_n;
  auto roll = t::make_swiss_roll(total, 23);
  IsomapParams params;
  params.n_neighbors = 10;
  params.dims = 2;
  params.threads = 2;
  auto partial = IsomapModel::train(roll.points.data(), train_n, 3, params);
  auto full = IsomapModel::train(roll.points.data(), total, 3, params);
  REQUIRE((partial.ok() && full.ok()));
  std::vector<float> held(held_n * 2);
  std::vector<float> residual(held_n);
  REQUIRE(partial->extend(roll.points.data() + train_n * 3, held_n, held.data(), residual.data()).ok());
  auto full_e = full->training_embedding();
  t::RowMatrixD partial_train = t::to_matrix(partial->training_embedding().data(), train_n, 2);
  t::RowMatrixD full_train = t::to_matrix(full_e.data(), train_n, 2);
  t::RowMatrixD full_held = t::to_matrix(full_e.data() + train_n * 2, held_n, 2);
  auto align = t::fit_procrustes(partial_train, full_train);  // fitted on training rows only
  double err = t::relative_rms(align.apply(t::to_matrix(held.data(), held_n, 2)), full_held);
  double train_err = t::relative_rms(align.apply(partial_train), full_train);
  MESSAGE("held-out relative RMS error vs full retrain: " << err << " (training rows: " << train_err << ")");
  // Measured 0.027 with 0.024 on the training rows themselves: the held-out
  // rows are placed as well as the retrain agrees with itself.
  CHECK(err <= 0.04);
  CHECK(err <= 1.3 * train_err + 0.002);
  CHECK(*std::max_element(residual.begin(), residual.end()) < 1.5f);
}

TEST_CASE("disconnected graph: far blobs are joined through their closest pairs") {
  const size_t per = 150, dims = 10;
  std::vector<float> x = t::gaussian_blob(per, dims, 0.0f, 1.0f, 1);
  for (float c : {60.0f, 150.0f}) {
    auto blob = t::gaussian_blob(per, dims, c, 1.0f, static_cast<uint64_t>(c));
    x.insert(x.end(), blob.begin(), blob.end());
  }
  IsomapParams params;
  params.n_neighbors = 6;
  params.dims = 3;
  params.threads = 2;
  IsomapTrainInfo info;
  auto model = IsomapModel::train(x.data(), 3 * per, dims, params, &info);
  REQUIRE_MESSAGE(model.ok(), model.status().ToString());
  CHECK(info.components == 3);
  CHECK(info.bridges == 2);
  for (float g : model->geodesic()) REQUIRE(std::isfinite(g));
  // The first axis orders the blobs: all of blob 0 on one side of blob 1, etc.
  auto e = model->training_embedding();
  auto mean_axis0 = [&](size_t blob) {
    double s = 0;
    for (size_t i = blob * per; i < (blob + 1) * per; ++i) s += e[i * 3];
    return s / per;
  };
  double m0 = mean_axis0(0), m1 = mean_axis0(1), m2 = mean_axis0(2);
  CHECK(((m0 < m1 && m1 < m2) || (m0 > m1 && m1 > m2)));
  CHECK(exactness_error(*model) <= 1e-5);
  // A point far from all blobs is flagged by its residual.
  std::vector<float> far(dims, 400.0f), out(3);
  float residual = 0;
  REQUIRE(model->extend(far.data(), 1, out.data(), &residual).ok());
  CHECK(residual > 50.0f);
}

TEST_CASE("duplicate rows are collapsed and still embed exactly") {
  auto roll = t::make_swiss_roll(400, 5);
  std::vector<float> x = roll.points;
  x.insert(x.end(), roll.points.begin(), roll.points.begin() + 3 * 50);  // 50 repeats
  x[2] = 0.0f;            // row 0 ...
  x[400 * 3 + 2] = -0.0f;  // ... and its repeat: -0 must equal +0 for deduplication
  IsomapParams params;
  params.dims = 2;
  params.threads = 1;
  IsomapTrainInfo info;
  auto model = IsomapModel::train(x.data(), 450, 3, params, &info);
  REQUIRE(model.ok());
  CHECK(info.duplicates_removed == 50);
  CHECK(model->n() == 400);
  std::vector<float> out(50 * 2);
  REQUIRE(model->extend(x.data() + 400 * 3, 50, out.data()).ok());
  auto e = model->training_embedding();
  for (size_t i = 0; i < 100; ++i) CHECK(out[i] == doctest::Approx(e[i]).epsilon(1e-5).scale(1.0));
}

TEST_CASE("bad parameters and inputs give InvalidArgument with the reason") {
  auto roll = t::make_swiss_roll(50, 9);
  const float* x = roll.points.data();
  auto train = [&](int k, int d, size_t n = 50, int threads = 1) {
    IsomapParams p;
    p.n_neighbors = k;
    p.dims = d;
    p.threads = threads;
    return IsomapModel::train(x, n, 3, p).status();
  };
  CHECK(train(0, 2).IsInvalidArgument());
  CHECK(train(50, 2).IsInvalidArgument());
  CHECK(train(5, 0).IsInvalidArgument());
  CHECK(train(5, 50).IsInvalidArgument());
  CHECK(train(5, 2, 1).IsInvalidArgument());
  CHECK(train(5, 2, 50, -1).IsInvalidArgument());
  CHECK(IsomapModel::train(x, 50, 0, IsomapParams{}).status().IsInvalidArgument());

  std::vector<float> bad = roll.points;
  bad[3 * 7 + 1] = std::nanf("");
  Status s = IsomapModel::train(bad.data(), 50, 3, IsomapParams{5, 2, 1}).status();
  CHECK(s.IsInvalidArgument());
  CHECK(s.message().find("row 7") != std::string::npos);

  // Points on a line: the centred geodesic kernel has rank 1.
  std::vector<float> line;
  for (int i = 0; i < 40; ++i) line.insert(line.end(), {static_cast<float>(i), 2.0f * i, -1.0f * i});
  CHECK(IsomapModel::train(line.data(), 40, 3, IsomapParams{4, 1, 1}).ok());
  Status too_many = IsomapModel::train(line.data(), 40, 3, IsomapParams{4, 2, 1}).status();
  CHECK(too_many.IsInvalidArgument());
  CHECK(too_many.message().find("spectrum") != std::string::npos);

  auto model = IsomapModel::train(x, 50, 3, IsomapParams{5, 2, 1});
  REQUIRE(model.ok());
  std::vector<float> out(2);
  float nan_row[3] = {0, std::numeric_limits<float>::infinity(), 0};
  CHECK(model->extend(nan_row, 1, out.data()).IsInvalidArgument());
  CHECK(model->extend(nullptr, 1, out.data()).IsInvalidArgument());
  CHECK(model->extend(nullptr, 0, nullptr).ok());

  // Finite rows far enough out to overflow the float kNN screen or the
  // coordinates: refused (naming the row), never embedded as inf or NaN.
  // 1e16 is still embedded, finitely.
  for (float big : {1e30f, 3e37f, 1e18f}) {
    float rows[2 * 3] = {roll.points[0], roll.points[1], roll.points[2], big, -big, big};
    std::vector<float> two(2 * 2);
    Status far = model->extend(rows, 2, two.data());
    CHECK(far.IsInvalidArgument());
    CHECK(far.message().find("row 1") != std::string::npos);
  }
  float large[3] = {1e16f, -1e16f, 1e16f};
  REQUIRE(model->extend(large, 1, out.data()).ok());
  CHECK(std::isfinite(out[0]));
  CHECK(std::isfinite(out[1]));
  // Under the input bound, far from training rows of a tiny spread (tiny
  // eigenvalues, so a huge scale): still finite. Such a row's squared
  // geodesic distances are nearly equal, and the eigenvectors sum to zero,
  // so they project out; the float-range guard after the projection is
  // defensive (not reached under the 1e17 input bound).
  std::vector<float> tiny(roll.points.begin(), roll.points.begin() + 50 * 3);
  for (float& v : tiny) v *= 1e-12f;
  auto narrow = IsomapModel::train(tiny.data(), 50, 3, IsomapParams{5, 2, 1});
  REQUIRE_MESSAGE(narrow.ok(), narrow.status().ToString());
  float rows[2 * 3] = {tiny[0], tiny[1], tiny[2], 1e16f, -1e16f, 1e16f};
  std::vector<float> two(2 * 2);
  REQUIRE(narrow->extend(rows, 2, two.data()).ok());
  for (float v : two) CHECK(std::isfinite(v));

  // The dimension bound (a stored model must fit one record).
  auto wide_roll = t::make_swiss_roll(1100, 9);
  Status wide = IsomapModel::train(wide_roll.points.data(), 1100, 3,
                                   IsomapParams{5, static_cast<int>(IsomapModel::kMaxDims) + 1, 1}).status();
  CHECK(wide.IsInvalidArgument());
  CHECK(wide.message().find("limit") != std::string::npos);
}
