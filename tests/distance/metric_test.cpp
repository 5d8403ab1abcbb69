// ERP, TWED and resampled Euclidean: against references, metric axioms,
// abandoning, ERP's bound; and the triple that shows DTW is not a metric.
#include <array>

#include <doctest/doctest.h>

#include "distance/distance_test_util.h"
#include "engine/distance/dtw.h"
#include "engine/distance/metric_distances.h"

namespace mocapdb::distance {
namespace {

using testing::OwnedSeq;
using testing::random_walk;

DistanceParams with_kind(DistanceKind kind) {
  DistanceParams p;
  p.kind = kind;
  return p;
}

TEST_CASE("ERP and TWED equal their full-matrix references") {
  std::mt19937_64 rng(21);
  Workspace ws;
  const uint32_t lengths[] = {1, 2, 7, 20, 45};
  for (uint32_t n : lengths) {
    for (uint32_t m : lengths) {
      const OwnedSeq x = random_walk(rng, n, 8), y = random_walk(rng, m, 8);
      INFO("n=", n, " m=", m);
      CHECK(testing::close(compute(x.view(), y.view(), with_kind(DistanceKind::kErp), kInfinity, ws),
                           testing::reference_erp(x.view(), y.view())));
      DistanceParams tw = with_kind(DistanceKind::kTwed);
      for (double nu : {0.001, 0.5}) {
        tw.twed_nu = nu;
        tw.twed_lambda = nu > 0.1 ? 0.0 : 1.0;
        CHECK(testing::close(compute(x.view(), y.view(), tw, kInfinity, ws),
                             testing::reference_twed(x.view(), y.view(), tw.twed_nu, tw.twed_lambda)));
      }
    }
  }
}

TEST_CASE("resampled Euclidean: identity at the target length, linear interpolation") {
  const float a[] = {0, 10, 1, 11};  // 2 frames x 2 dims
  float out[3 * 2];
  resample_linear(SeqView{a, 2, 2}, 3, out);
  CHECK(out[0] == 0.0f);
  CHECK(out[1] == 10.0f);
  CHECK(out[2] == 0.5f);
  CHECK(out[3] == 10.5f);
  CHECK(out[4] == 1.0f);
  CHECK(out[5] == 11.0f);
  std::mt19937_64 rng(2);
  const OwnedSeq x = random_walk(rng, 32, 4), y = random_walk(rng, 32, 4);
  double sum = 0;
  for (uint32_t t = 0; t < 32; ++t) sum += testing::frame_sq(x.view(), t, y.view(), t);
  Workspace ws;
  CHECK(testing::close(compute(x.view(), y.view(), with_kind(DistanceKind::kEuclidean), kInfinity, ws),
                       std::sqrt(sum)));
}

TEST_CASE("ERP, TWED and Euclidean satisfy the triangle inequality on random triples") {
  std::mt19937_64 rng(777);
  std::uniform_int_distribution<uint32_t> len(3, 60);
  Workspace ws;
  for (DistanceKind kind : {DistanceKind::kErp, DistanceKind::kTwed, DistanceKind::kEuclidean}) {
    const DistanceParams p = with_kind(kind);
    CHECK(is_metric(kind));
    int tight = 0;
    for (int trial = 0; trial < 300; ++trial) {
      // Half the triples are warped copies of one walk (nearly degenerate).
      const OwnedSeq x = random_walk(rng, len(rng), 8, 0.3);
      const bool warped = trial % 2 == 0;
      const OwnedSeq y = warped ? testing::warp(rng, x, 0.05) : random_walk(rng, len(rng), 8, 0.05);
      const OwnedSeq z = warped ? testing::warp(rng, y, 0.05) : random_walk(rng, len(rng), 8, 1.0);
      const double xy = compute(x.view(), y.view(), p, kInfinity, ws);
      const double yz = compute(y.view(), z.view(), p, kInfinity, ws);
      const double xz = compute(x.view(), z.view(), p, kInfinity, ws);
      INFO(distance_name(kind), " trial ", trial);
      CHECK(xz <= (xy + yz) * (1 + 1e-6));
      CHECK(xy <= (xz + yz) * (1 + 1e-6));
      CHECK(yz <= (xy + xz) * (1 + 1e-6));
      CHECK(testing::close(xy, compute(y.view(), x.view(), p, kInfinity, ws), 1e-6));  // symmetric
      CHECK(compute(x.view(), x.view(), p, kInfinity, ws) == 0.0);
      if (xz > 0.9 * (xy + yz)) ++tight;
    }
    MESSAGE(distance_name(kind), ": ", tight, "/300 triples within 10% of equality");
  }
}

TEST_CASE("DTW violates the triangle inequality (why the metric distances exist)") {
  // a = nine zeros, b = nine ones, c = (0, 1): c is close to both, but a and
  // b are far apart because DTW may repeat c's frames for free.
  std::vector<float> a(9, 0.0f), b(9, 1.0f), c = {0.0f, 1.0f};
  const SeqView va{a.data(), 9, 1}, vb{b.data(), 9, 1}, vc{c.data(), 2, 1};
  DistanceParams p;
  p.band = 1.0;
  Workspace ws;
  const double ab = compute(va, vb, p, kInfinity, ws);
  const double ac = compute(va, vc, p, kInfinity, ws);
  const double cb = compute(vc, vb, p, kInfinity, ws);
  CHECK(ab == doctest::Approx(3.0));
  CHECK(ac == doctest::Approx(1.0));
  CHECK(cb == doctest::Approx(1.0));
  CHECK(ab > ac + cb);
  // The metric distances keep it: ERP(a, b) <= ERP(a, c) + ERP(c, b).
  for (DistanceKind kind : {DistanceKind::kErp, DistanceKind::kTwed, DistanceKind::kEuclidean}) {
    const DistanceParams m = with_kind(kind);
    CHECK(compute(va, vb, m, kInfinity, ws) <=
          compute(va, vc, m, kInfinity, ws) + compute(vc, vb, m, kInfinity, ws) + 1e-9);
  }
}

TEST_CASE("DTW violates the triangle inequality on some random-walk triples at a 10% band") {
  std::mt19937_64 rng(31337);
  std::uniform_int_distribution<uint32_t> len(5, 40);
  Workspace ws;
  DistanceParams p;
  int violations = 0;
  for (int trial = 0; trial < 3000 && violations == 0; ++trial) {
    const OwnedSeq x = random_walk(rng, len(rng), 2, 0.5), y = random_walk(rng, len(rng), 2, 0.5),
                   z = random_walk(rng, len(rng), 2, 0.5);
    const double xy = compute(x.view(), y.view(), p, kInfinity, ws);
    const double yz = compute(y.view(), z.view(), p, kInfinity, ws);
    const double xz = compute(x.view(), z.view(), p, kInfinity, ws);
    if (xz > xy + yz || xy > xz + yz || yz > xy + xz) ++violations;
  }
  CHECK(violations > 0);
}

TEST_CASE("metric distances: abandoning gives +inf or the exact value") {
  std::mt19937_64 rng(55);
  std::uniform_int_distribution<uint32_t> len(1, 50);
  std::uniform_real_distribution<double> frac(0.0, 1.5);
  Workspace ws;
  for (DistanceKind kind : {DistanceKind::kErp, DistanceKind::kTwed, DistanceKind::kEuclidean}) {
    const DistanceParams p = with_kind(kind);
    int abandoned = 0;
    for (int trial = 0; trial < 200; ++trial) {
      const OwnedSeq x = random_walk(rng, len(rng), 8), y = random_walk(rng, len(rng), 8);
      const double exact = compute(x.view(), y.view(), p, kInfinity, ws);
      const double threshold = exact * frac(rng);
      const double got = compute(x.view(), y.view(), p, threshold, ws);
      if (got == kInfinity) {
        ++abandoned;
        CHECK(exact > threshold);
      } else {
        CHECK(got == exact);
      }
      CHECK(compute(x.view(), y.view(), p, exact, ws) == exact);
    }
    CHECK(abandoned > 20);
  }
}

TEST_CASE("DTW's ERP term: banded ERP, the sum, abandoning, bounds and the scale") {
  std::mt19937_64 rng(77);
  std::uniform_int_distribution<uint32_t> len(1, 60);
  std::uniform_real_distribution<double> frac(0.0, 1.5);
  Workspace ws;
  DistanceParams plain;  // DTW, band 0.1
  DistanceParams fused = plain;
  fused.erp_weight = 0.5;
  fused.erp_scale = 0.25;
  CHECK(fused.erp_factor() == 0.125);
  DistanceParams erp_kind = fused;
  erp_kind.kind = DistanceKind::kErp;
  CHECK(erp_kind.erp_factor() == 0.0);  // the term belongs to DTW only
  int abandoned = 0, bound_useful = 0;
  for (int trial = 0; trial < 300; ++trial) {
    const OwnedSeq x = random_walk(rng, len(rng), 8), y = random_walk(rng, len(rng), 8);
    const double erp_full = erp(x.view(), y.view(), kInfinity, ws);
    CHECK(testing::close(erp_full, testing::reference_erp(x.view(), y.view())));
    CHECK(erp_banded(x.view(), y.view(), 5.0, kInfinity, ws) == erp_full);  // a band >= 1 is every cell
    const double e10 = erp_banded(x.view(), y.view(), 0.1, kInfinity, ws);
    const double e30 = erp_banded(x.view(), y.view(), 0.3, kInfinity, ws);
    CHECK(e10 >= e30 * (1 - 1e-12));  // fewer paths, a larger minimum
    CHECK(e30 >= erp_full * (1 - 1e-12));
    CHECK(testing::close(e10, testing::reference_erp(x.view(), y.view(), 0.1)));
    CHECK(testing::close(e30, testing::reference_erp(x.view(), y.view(), 0.3)));
    {  // bench query's scalar baseline: the same value, every band cell counted once
      std::vector<double> matrix;
      uint64_t cells = 0;
      CHECK(testing::close(erp_banded_reference_full_matrix(x.view(), y.view(), 0.1, matrix, &cells), e10));
      CHECK(testing::close(erp_banded_reference_full_matrix(x.view(), y.view(), 5.0, matrix), erp_full));
      uint64_t dtw_cells = 0;
      dtw_reference_full_matrix(x.view(), y.view(), 0.1, matrix, &dtw_cells);
      CHECK(cells == dtw_cells);
    }
    const double dtw_only = compute(x.view(), y.view(), plain, kInfinity, ws);
    const double exact = compute(x.view(), y.view(), fused, kInfinity, ws);
    CHECK(exact == dtw_only + 0.125 * e10);
    const double threshold = exact * frac(rng);
    const double got = compute(x.view(), y.view(), fused, threshold, ws);
    if (got == kInfinity) {
      ++abandoned;
      CHECK(exact > threshold);
    } else {
      CHECK(got == exact);
    }
    CHECK(compute(x.view(), y.view(), fused, exact, ws) == exact);
    const SeqSummary ys = summarize(y.view(), fused);
    const double lb = lower_bound(x.view(), y.view(), ys, fused, kInfinity);
    CHECK(lb <= exact);
    bound_useful += lb > lower_bound(x.view(), y.view(), ys, plain, kInfinity);
  }
  CHECK(abandoned > 30);
  CHECK(bound_useful > 100);  // the ERP part's bound adds to DTW's
  // A tiny weight: the ERP part's budget (threshold - DTW) is then far below
  // the threshold's rounding; a distance at its own threshold is kept.
  DistanceParams tiny = plain;
  tiny.erp_weight = 1e-11;
  tiny.erp_scale = 1;
  for (int trial = 0; trial < 200; ++trial) {
    const OwnedSeq x = random_walk(rng, len(rng), 8), y = random_walk(rng, len(rng), 8);
    const double exact = compute(x.view(), y.view(), tiny, kInfinity, ws);
    CHECK(compute(x.view(), y.view(), tiny, exact, ws) == exact);
  }
  // The scale: deterministic, the median DTW over the median banded ERP.
  std::vector<OwnedSeq> seqs;
  std::vector<SeqView> views;
  for (int i = 0; i < 40; ++i) seqs.push_back(random_walk(rng, 10 + i, 8));
  for (const auto& s : seqs) views.push_back(s.view());
  const double scale = erp_scale_for(views, 0.1, 200);
  CHECK(scale > 0);
  CHECK(erp_scale_for(views, 0.1, 200) == scale);
  CHECK(erp_scale_for({views[0]}, 0.1) == 0.0);
  CHECK(erp_scale_for({}, 0.1) == 0.0);
  DistanceParams bad = fused;
  bad.erp_weight = -1;
  CHECK(check_params(bad).IsInvalidArgument());
  bad.erp_weight = 0.5;
  bad.erp_scale = std::numeric_limits<double>::quiet_NaN();
  CHECK(check_params(bad).IsInvalidArgument());
}

TEST_CASE("the ERP term on the DTW's kept costs equals the ERP computing its own, bit for bit") {
  std::mt19937_64 rng(91);
  std::uniform_int_distribution<uint32_t> len(1, 70);
  Workspace ws, own;
  for (int trial = 0; trial < 200; ++trial) {
    const OwnedSeq x = random_walk(rng, len(rng), 16), y = random_walk(rng, len(rng), 16);
    const double band = std::array<double, 5>{0.0, 0.05, 0.1, 0.3, 1.0}[trial % 5];
    const CostLayout layout = trial % 2 ? CostLayout::kTransposed : CostLayout::kRowMajor;
    const double plain = dtw_squared(x.view(), y.view(), band, kInfinity, nullptr, own, layout);
    float* costs = nullptr;
    const double kept = dtw_squared(x.view(), y.view(), band, kInfinity, nullptr, ws, layout, &costs);
    REQUIRE(costs == ws.band_costs.data());
    CHECK(kept == plain);  // keeping the costs changes nothing of the DTW
    INFO("n=", x.view().frames, " m=", y.view().frames, " band=", band);
    const double own_erp = erp_banded(x.view(), y.view(), band, kInfinity, own);
    // Abandoning on the reused costs as on its own (thresholds below and at the value).
    const double threshold = trial % 3 == 0 ? own_erp * 0.7 : trial % 3 == 1 ? own_erp : kInfinity;
    const double reused = erp_banded(x.view(), y.view(), band, threshold, ws, costs);
    if (reused == kInfinity) {
      CHECK(own_erp > threshold);
    } else {
      CHECK(reused == own_erp);
    }
  }
  // A band over the workspace's cap keeps no costs; the sum is the same.
  DistanceParams fused;
  fused.erp_weight = 0.5;
  fused.erp_scale = 0.2;
  const OwnedSeq x = random_walk(rng, 60, 16), y = random_walk(rng, 50, 16);
  const double with_costs = compute(x.view(), y.view(), fused, kInfinity, ws);
  Workspace capped;
  capped.max_kept_costs = 10;
  float sentinel = 0;
  float* costs = &sentinel;  // dtw_squared must clear it
  dtw_squared(x.view(), y.view(), 0.1, kInfinity, nullptr, capped, CostLayout::kRowMajor, &costs);
  CHECK(costs == nullptr);
  CHECK(capped.band_costs.empty());
  CHECK(compute(x.view(), y.view(), fused, kInfinity, capped) == with_costs);
  CHECK(capped.band_costs.empty());
}

TEST_CASE("ERP lower bound never exceeds ERP and is often useful") {
  std::mt19937_64 rng(66);
  std::uniform_int_distribution<uint32_t> len(1, 60);
  Workspace ws;
  const DistanceParams p = with_kind(DistanceKind::kErp);
  double bound_total = 0, erp_total = 0;
  for (int trial = 0; trial < 300; ++trial) {
    // Offsets far from the origin stress the float rounding of stored sums.
    const OwnedSeq x = random_walk(rng, len(rng), 8, trial % 3 ? 0.3 : 5.0);
    const OwnedSeq y = random_walk(rng, len(rng), 8);
    const double exact = compute(x.view(), y.view(), p, kInfinity, ws);
    const double lb = lower_bound(x.view(), y.view(), summarize(y.view(), p), p, kInfinity);
    CHECK(lb <= exact);
    CHECK(lb >= 0);
    bound_total += lb;
    erp_total += exact;
  }
  CHECK(bound_total > 0.1 * erp_total);
}

TEST_CASE("TWED length bound never exceeds TWED") {
  std::mt19937_64 rng(67);
  std::uniform_int_distribution<uint32_t> len(1, 60);
  Workspace ws;
  DistanceParams p = with_kind(DistanceKind::kTwed);
  for (int trial = 0; trial < 200; ++trial) {
    p.twed_lambda = trial % 2 ? 1.0 : 0.0;
    const OwnedSeq x = random_walk(rng, len(rng), 8), y = random_walk(rng, len(rng), 8);
    const double lb = lower_bound(x.view(), y.view(), summarize(y.view(), p), p, kInfinity);
    CHECK(lb <= compute(x.view(), y.view(), p, kInfinity, ws));
    if (x.frames != y.frames && p.twed_lambda > 0) CHECK(lb > 0);
  }
}

TEST_CASE("distance names round-trip; bad names and parameters are clear errors") {
  for (DistanceKind kind : {DistanceKind::kDtw, DistanceKind::kErp, DistanceKind::kTwed,
                            DistanceKind::kEuclidean}) {
    const auto parsed = parse_distance_name(distance_name(kind));
    REQUIRE(parsed.ok());
    CHECK(*parsed == kind);
  }
  const auto bad = parse_distance_name("manhattan");
  CHECK(bad.status().IsInvalidArgument());
  CHECK(bad.status().message().find("manhattan") != std::string::npos);
  DistanceParams p;
  CHECK(check_params(p).ok());
  p.band = -0.1;
  CHECK(check_params(p).IsInvalidArgument());
  p = DistanceParams{};
  p.twed_nu = 0;
  CHECK(check_params(p).IsInvalidArgument());
  p = DistanceParams{};
  p.euclidean_length = 1;
  CHECK(check_params(p).IsInvalidArgument());
  const float nan_frame[] = {0.0f, std::numeric_limits<float>::quiet_NaN()};
  const Status s = check_sequence(SeqView{nan_frame, 1, 2});
  CHECK(s.IsInvalidArgument());
  CHECK(s.message().find("frame 0, dim 1") != std::string::npos);
  CHECK(check_sequence(SeqView{nan_frame, 0, 2}).IsInvalidArgument());
  CHECK(check_sequence(SeqView{nullptr, 3, 2}).IsInvalidArgument());
  CHECK(check_sequence(SeqView{nan_frame, 1, 1}).ok());
}

TEST_CASE("parameters that check_params rejects never crash compute or the scans") {
  std::mt19937_64 rng(9);
  const OwnedSeq x = random_walk(rng, 12, 4), y = random_walk(rng, 30, 4);
  Workspace ws;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (DistanceKind kind : {DistanceKind::kDtw, DistanceKind::kErp, DistanceKind::kTwed,
                            DistanceKind::kEuclidean}) {
    DistanceParams p = with_kind(kind);
    p.band = nan;
    p.twed_nu = nan;
    p.twed_lambda = -5;
    p.euclidean_length = 0;
    CHECK_FALSE(check_params(p).ok());
    const double d = compute(x.view(), y.view(), p, kInfinity, ws);
    CHECK_FALSE(std::isnan(d));
    p.euclidean_length = 4000000000u;
    CHECK_FALSE(std::isnan(compute(x.view(), y.view(), p, kInfinity, ws)));
  }
}

}  // namespace
}  // namespace mocapdb::distance
