// Non-metric distance (squared Euclidean breaks the triangle inequality):
// slack 0 loses true results, the calibrated slack restores the target recall.
#include <doctest/doctest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <random>
#include <set>
#include <span>
#include <thread>

#include "engine/index/dri.h"
#include "engine/index/dri_query.h"
#include "engine/index/slack_calibration.h"
#include "point_cloud.h"

namespace mocapdb::index {
namespace {

using testing::brute_force;
using testing::brute_knn;
using testing::brute_range;
using testing::make_cloud;
using testing::make_query;
using testing::Metric;
using testing::Point;
using testing::PointCloud;

struct Recall {
  double knn = 0, range = 0;
  uint64_t knn_distances = 0;
};

// Mean recall over held-out queries (not the index's sample queries).
Recall measure(const PointCloud& cloud, const DriIndex& idx, double slack, uint64_t seed, int queries) {
  std::mt19937_64 rng(seed + 999);
  Recall r;
  QueryOptions options;
  options.slack = slack;
  for (int t = 0; t < queries; ++t) {
    const Point q = make_query(cloud, rng);
    const std::vector<float> qd = cloud.ref_dist(idx, q);
    const std::vector<Hit> all = brute_force(cloud, idx, q);
    QueryStats st;
    auto knn = knn_query(idx, qd, 10, cloud.to(q), options, &st);
    REQUIRE(knn.ok());
    r.knn += testing::recall(brute_knn(all, 10), *knn);
    r.knn_distances += st.distances_computed;
    const double eps = all[10].distance;
    auto range = range_query(idx, qd, eps, cloud.to(q), options, nullptr);
    REQUIRE(range.ok());
    r.range += testing::recall(brute_range(all, eps), *range);
  }
  r.knn /= queries;
  r.range /= queries;
  r.knn_distances /= static_cast<uint64_t>(queries);
  return r;
}

TEST_CASE("Non-metric distance: slack 0 loses recall, calibrated slack keeps the target") {
  const int queries = 60;
  double worst_zero = 1;
  for (uint64_t seed = 1; seed <= 3; ++seed) {
    CAPTURE(seed);
    const PointCloud cloud = make_cloud(seed, 1500, 6, 15, Metric::kSquaredEuclidean);
    DriParams p;
    p.seed = seed;
    p.sample_queries = 128;
    auto idx = build_dri(cloud.ids, cloud.pair(), p);
    REQUIRE(idx.ok());
    const Recall zero = measure(cloud, *idx, 0, seed, queries);
    auto cal = calibrate_slack(*idx, cloud.pair(), 0.99);
    REQUIRE(cal.ok());
    CHECK(cal->recall_at_slack >= 0.99);
    CHECK(cal->queries == 256);  // SlackCalibrationOptions::max_queries
    CHECK(cal->pairs == 256 * 20);  // k = 10 plain and 10 without the 100 nearest (far_skip)
    const Recall tuned = measure(cloud, *idx, cal->slack, seed, queries);
    MESSAGE("seed " << seed << ": slack 0 recall knn " << zero.knn << " range " << zero.range << " ("
            << zero.knn_distances << " distances/query); calibrated slack " << cal->slack << " (scale "
            << idx->scale << ", sample recall at 0: " << cal->recall_at_zero << ") recall knn " << tuned.knn
            << " range " << tuned.range << " (" << tuned.knn_distances << " distances/query)");
    worst_zero = std::min(worst_zero, zero.knn);
    // Held-out queries: the target holds up to sampling noise (stated floor).
    CHECK(tuned.knn >= 0.98);
    CHECK(tuned.range >= 0.98);
    CHECK(tuned.knn >= zero.knn);
  }
  CHECK(worst_zero < 1.0);  // the paper's bounds are not safe here
}

// The index over a cloud with the default parameters and the given seed.
DriIndex seeded_index(const PointCloud& cloud, uint64_t seed) {
  DriParams p;
  p.seed = seed;
  auto idx = build_dri(cloud.ids, cloud.pair(), p);
  REQUIRE(idx.ok());
  return std::move(idx).value();
}

// k-NN recall of held-out queries whose `skip` nearest points are filtered
// out (a query from a condition the index lacks), against brute force.
double far_recall(const PointCloud& cloud, const DriIndex& idx, double slack, uint64_t seed, int queries, size_t skip) {
  std::mt19937_64 rng(seed + 4242);
  double recall = 0;
  for (int t = 0; t < queries; ++t) {
    const Point q = make_query(cloud, rng);
    const std::vector<Hit> all = brute_force(cloud, idx, q);
    std::set<ClipId> hidden;
    for (size_t i = 0; i < skip; ++i) hidden.insert(all[i].clip);
    QueryOptions options;
    options.slack = slack;
    options.filter = [&](ClipId c) { return hidden.count(c) == 0; };
    auto knn = knn_query(idx, cloud.ref_dist(idx, q), 10, cloud.to(q), options, nullptr);
    REQUIRE(knn.ok());
    const std::vector<Hit> eligible(all.begin() + static_cast<std::ptrdiff_t>(skip), all.end());
    recall += testing::recall(brute_knn(eligible, 10), *knn);
  }
  return recall / queries;
}

TEST_CASE("k-NN with k at the eligible count returns every eligible clip, whatever the slack's bounds miss") {
  // Squared Euclidean at slack 0: upper bounds that are not ones. With as
  // many candidates as k, every candidate is an answer, so the radius must
  // not be tightened to their largest upper bound (a clip beyond it would
  // be abandoned and the answer come back short).
  for (uint64_t seed = 1; seed <= 3; ++seed) {
    CAPTURE(seed);
    const PointCloud cloud = make_cloud(seed, 1500, 6, 15, Metric::kSquaredEuclidean);
    DriParams p;
    p.seed = seed;
    p.sample_queries = 64;
    auto idx = build_dri(cloud.ids, cloud.pair(), p);
    REQUIRE(idx.ok());
    std::set<ClipId> kept;
    for (size_t i = 0; i < cloud.ids.size(); i += 250) kept.insert(cloud.ids[i]);
    QueryOptions options;
    options.slack = 0;
    options.filter = [&](ClipId c) { return kept.count(c) > 0; };
    std::mt19937_64 rng(seed + 5);
    int short_answers = 0;
    for (int t = 0; t < 60; ++t) {
      const Point q = make_query(cloud, rng);
      const std::vector<float> qd = cloud.ref_dist(*idx, q);
      for (size_t k : {kept.size(), kept.size() + 2}) {
        QueryStats st;
        auto knn = knn_query(*idx, qd, k, cloud.to(q), options, &st);
        REQUIRE(knn.ok());
        CAPTURE(k);
        CAPTURE(st.dropped_by_lower_bound);
        CHECK(knn->size() == kept.size());
        CHECK(st.answers_short == 0);
      }
      // One fewer than the eligible: the tightened radius may lose answers here
      // (the bounds are not ones); the answer then says it is short and the
      // check fails (mode auto answers by the exact scan).
      QueryStats st;
      auto knn = knn_query(*idx, qd, kept.size() - 1, cloud.to(q), options, &st);
      REQUIRE(knn.ok());
      CHECK(knn->size() + st.answers_short == kept.size() - 1);
      if (knn->size() < kept.size() - 1) {
        ++short_answers;
        CHECK(answer_check_failed(st, 0));
      }
    }
    MESSAGE("seed ", seed, ": ", short_answers, " of 60 queries at k = eligible - 1 came back short (and said so)");
  }
}

TEST_CASE("Calibration with far_skip keeps the target for queries whose nearest clips are filtered out") {
  double plain_worst = 1;
  for (uint64_t seed = 1; seed <= 3; ++seed) {
    CAPTURE(seed);
    const PointCloud cloud = make_cloud(seed, 1500, 6, 15, Metric::kSquaredEuclidean);
    const DriIndex index = seeded_index(cloud, seed);
    const DriIndex* idx = &index;
    SlackCalibrationOptions plain_options;
    plain_options.far_skip = 0;
    auto plain = calibrate_slack(*idx, cloud.pair(), 0.99, plain_options);
    auto far = calibrate_slack(*idx, cloud.pair(), 0.99);
    REQUIRE(plain.ok());
    REQUIRE(far.ok());
    CHECK(plain->pairs == 256 * 10);
    CHECK(far->slack >= plain->slack);
    const double plain_recall = far_recall(cloud, *idx, plain->slack, seed, 60, 100);
    const double far_recall_ = far_recall(cloud, *idx, far->slack, seed, 60, 100);
    MESSAGE("seed " << seed << ": 100 nearest filtered out: slack " << plain->slack << " (plain) recall " << plain_recall
            << ", slack " << far->slack << " (far_skip 100) recall " << far_recall_);
    plain_worst = std::min(plain_worst, plain_recall);
    CHECK(far_recall_ >= 0.98);
    CHECK(far_recall_ >= plain_recall);
  }
  CHECK(plain_worst < 0.98);  // what far_skip is for: the plain calibration misses them
}

TEST_CASE("Slack 1/2 is exact for squared Euclidean, which obeys d(x,z) <= 2 (d(x,y) + d(y,z))") {
  for (uint64_t seed = 1; seed <= 3; ++seed) {
    CAPTURE(seed);
    const PointCloud cloud = make_cloud(seed, 800, 5, 10, Metric::kSquaredEuclidean);
    const DriIndex index = seeded_index(cloud, seed);
    const DriIndex* idx = &index;
    std::mt19937_64 rng(seed + 5);
    QueryOptions exact_enough;
    exact_enough.slack = 0.5;
    QueryOptions unsafe;
    unsafe.slack = 0;
    double recall_unsafe = 0;
    for (int t = 0; t < 40; ++t) {
      const Point q = make_query(cloud, rng);
      const std::vector<float> qd = cloud.ref_dist(*idx, q);
      const std::vector<Hit> all = brute_force(cloud, *idx, q);
      auto knn = knn_query(*idx, qd, 10, cloud.to(q), exact_enough, nullptr);
      REQUIRE(knn.ok());
      CHECK(testing::recall(brute_knn(all, 10), *knn) == 1.0);
      const double eps = all[15].distance;
      auto range = range_query(*idx, qd, eps, cloud.to(q), exact_enough, nullptr);
      REQUIRE(range.ok());
      CHECK(testing::recall(brute_range(all, eps), *range) == 1.0);
      auto loose = knn_query(*idx, qd, 10, cloud.to(q), unsafe, nullptr);
      REQUIRE(loose.ok());
      recall_unsafe += testing::recall(brute_knn(all, 10), *loose) / 40;
    }
    MESSAGE("seed " << seed << ": k-NN recall at slack 0: " << recall_unsafe);
  }
  QueryOptions bad;
  bad.slack = 1.0;
  const PointCloud cloud = make_cloud(1, 100, 3, 3, Metric::kEuclidean);
  auto idx = build_dri(cloud.ids, cloud.pair(), DriParams{});
  REQUIRE(idx.ok());
  std::mt19937_64 rng(1);
  const Point q = make_query(cloud, rng);
  CHECK(knn_query(*idx, cloud.ref_dist(*idx, q), 3, cloud.to(q), bad, nullptr).status().IsInvalidArgument());
}

// The largest slack the answers' reference bounds need, recomputed here
// from the definition (dri_query.h, QueryStats::answer_slack_needed).
double slack_needed_by(const DriIndex& idx, std::span<const float> qd, const std::vector<Hit>& hits) {
  double need = 0;
  for (size_t i = 0; i < hits.size() && i < 10; ++i) {  // the nearest kAnswersChecked
    const Hit& h = hits[i];
    const ClipRow* row = find_row(idx, h.clip);
    REQUIRE(row != nullptr);
    for (size_t j = 0; j < qd.size(); ++j) {
      const double a = qd[j], b = row->ref_dist[j];
      need = std::max(need, (std::fabs(a - b) - 1e-6 * (a + b) - h.distance) / std::max(a, b));
    }
  }
  return need;
}

TEST_CASE("The answers' check: a missed reference clip is a lost answer, the slack needed is the answers' own") {
  // Squared Euclidean at slack 0: the bounds fail on many queries.
  const PointCloud cloud = make_cloud(4, 1200, 6, 12, Metric::kSquaredEuclidean);
  const DriIndex idx = seeded_index(cloud, 4);
  std::set<ClipId> references;
  for (const Reference& r : idx.references) references.insert(r.clip);
  std::mt19937_64 rng(41);
  size_t knn_lossy = 0, knn_flagged = 0, range_flagged = 0, over_slack = 0, range_by_upper_bound = 0;
  for (const double slack : {0.0, 0.3}) {
    QueryOptions options;
    options.slack = slack;
    for (int t = 0; t < 150; ++t) {
      Point q;
      if (t % 3 == 0) {  // a reference clip as the query, excluded: its row is exact for it
        options.exclude = idx.references[rng() % idx.references.size()].clip;
        q = cloud.points.at(options.exclude);
      } else {
        options.exclude = kNoClip;
        q = make_query(cloud, rng);
      }
      // Every other query filtered: ineligible references are never missed.
      if (t % 2 == 1) options.filter = [](ClipId c) { return c % 3 != 0; };
      else options.filter = nullptr;
      CAPTURE(slack);
      CAPTURE(t);
      const std::vector<float> qd = cloud.ref_dist(idx, q);
      const std::vector<Hit> all = brute_force(cloud, idx, q, options);
      for (size_t k : {size_t{1}, size_t{10}, size_t{50}}) {
        QueryStats st;
        auto knn = knn_query(idx, qd, k, cloud.to(q), options, &st);
        REQUIRE(knn.ok());
        const std::vector<Hit> truth = brute_knn(all, k);
        // Missing: the reference clips strictly inside the true k-th distance
        // that the answers lack (ties at the k-th are not counted).
        uint64_t missing = 0;
        const double kth = truth.back().distance;
        for (const Hit& h : truth) {
          const bool answered = std::any_of(knn->begin(), knn->end(), [&](const Hit& g) { return g.clip == h.clip; });
          if (references.count(h.clip) && h.distance * (1 + 1e-5) < kth && !answered) ++missing;
        }
        if (missing > 0) CHECK(st.references_missed > 0);  // a lost reference is always seen
        if (st.references_missed > 0) CHECK(testing::recall(truth, *knn) < 1.0);  // and never imagined
        CHECK(st.answer_slack_needed == doctest::Approx(slack_needed_by(idx, qd, *knn)).epsilon(1e-9));
        knn_lossy += testing::recall(truth, *knn) < 1.0;
        knn_flagged += st.references_missed > 0;
        over_slack += st.answer_slack_needed > slack;
      }
      const double eps = all[20].distance;
      QueryStats st;
      auto range = range_query(idx, qd, eps, cloud.to(q), options, &st);
      REQUIRE(range.ok());
      const std::vector<Hit> truth = brute_range(all, eps);
      if (st.references_missed > 0) CHECK(testing::recall(truth, *range) < 1.0);
      // Hits the upper bound accepted have their distance recomputed (the
      // default): measured like the others.
      CHECK(st.answer_slack_needed == doctest::Approx(slack_needed_by(idx, qd, *range)).epsilon(1e-9));
      range_by_upper_bound += std::any_of(range->begin(), range->begin() + std::min<std::ptrdiff_t>(10, static_cast<std::ptrdiff_t>(range->size())),
                                          [](const Hit& h) { return h.by_upper_bound; });
      for (const Hit& h : truth)
        if (references.count(h.clip) && h.distance * (1 + 1e-5) < eps &&
            std::none_of(range->begin(), range->end(), [&](const Hit& g) { return g.clip == h.clip; }))
          CHECK(st.references_missed > 0);
      range_flagged += st.references_missed > 0;
    }
  }
  MESSAGE("k-NN answers losing neighbours: " << knn_lossy << ", a reference among them: " << knn_flagged
          << ", needing more than the slack: " << over_slack << "; range queries missing a reference: " << range_flagged);
  CHECK(knn_lossy > 0);
  CHECK(knn_flagged > 0);  // the test reaches both outcomes
  CHECK(range_flagged > 0);
  CHECK(over_slack > 0);
  CHECK(range_by_upper_bound > 0);
}

TEST_CASE("answer_check_failed: a missed reference, or answers that needed over 0.9 of the slack") {
  QueryStats st;
  CHECK_FALSE(answer_check_failed(st, 0.4));
  CHECK_FALSE(answer_check_failed(st, 0));  // a metric's answers need nothing
  st.answer_slack_needed = 0.89 * 0.4;
  CHECK_FALSE(answer_check_failed(st, 0.4));
  st.answer_slack_needed = 0.91 * 0.4;
  CHECK(answer_check_failed(st, 0.4));
  CHECK_FALSE(answer_check_failed(st, 0.5));
  st.answer_slack_needed = 1e-9;
  CHECK(answer_check_failed(st, 0));  // any overshoot at slack 0
  st.answer_slack_needed = 0;
  st.references_missed = 1;
  CHECK(answer_check_failed(st, 0.99));
}

// A batch evaluator as a query's workers would run it: the round split over
// `threads` real threads, every distance abandoned (+inf) above the round's
// radius, as a tight early-abandoning distance would.
QueryOptions with_batch(QueryOptions o, const QueryDistance& dist, int threads) {
  o.distance_batch = [&dist, threads](std::span<const ClipId> clips, double abandon, std::span<double> out) {
    std::vector<std::thread> pool;
    for (int t = 0; t < threads; ++t)
      pool.emplace_back([&, t] {
        for (size_t i = static_cast<size_t>(t); i < clips.size(); i += static_cast<size_t>(threads)) {
          const double d = dist(clips[i], abandon);
          out[i] = d <= abandon ? d : std::numeric_limits<double>::infinity();
        }
      });
    for (auto& th : pool) th.join();
  };
  return o;
}

void check_same_hits(const std::vector<Hit>& a, const std::vector<Hit>& b) {
  REQUIRE(a.size() == b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    CHECK(a[i].clip == b[i].clip);
    CHECK(a[i].distance == b[i].distance);
    CHECK(a[i].by_upper_bound == b[i].by_upper_bound);
  }
}

TEST_CASE("Candidate rounds evaluated at once, on any number of threads, answer like rounds evaluated in turn") {
  // A calibrated slack on a non-metric distance: the bounds are still wrong
  // often enough (recall ~0.99) that a visit whose rounds were not fixed in
  // advance would answer differently.
  for (uint64_t seed = 1; seed <= 2; ++seed) {
    CAPTURE(seed);
    const PointCloud cloud = make_cloud(seed, 1500, 6, 15, Metric::kSquaredEuclidean);
    DriParams p;
    p.seed = seed;
    auto idx = build_dri(cloud.ids, cloud.pair(), p);
    REQUIRE(idx.ok());
    auto cal = calibrate_slack(*idx, cloud.pair(), 0.99);
    REQUIRE(cal.ok());
    std::mt19937_64 rng(seed + 77);
    QueryOptions in_turn;
    in_turn.slack = cal->slack;
    uint64_t computed = 0, row_order_queries = 0;
    size_t short_min_calls = 0, long_min_calls = 0;  // distance_batch calls under batch_min_seconds
    for (int t = 0; t < 30; ++t) {
      // Every other query leaves bound order after its first round: the
      // rounds after the switch are fixed as before.
      in_turn.row_order_after = t % 2 ? 1 : SIZE_MAX;
      in_turn.row_order_min = 0;
      in_turn.row_order_round = t % 4 == 1 ? QueryOptions::kRound : QueryOptions{}.row_order_round;
      const Point q = make_query(cloud, rng);
      const std::vector<float> qd = cloud.ref_dist(*idx, q);
      const QueryDistance dist = cloud.to(q);
      QueryStats base_stats;
      auto base = knn_query(*idx, qd, 10, dist, in_turn, &base_stats);
      REQUIRE(base.ok());
      REQUIRE(base->size() == 10);
      const double eps = base->back().distance;
      auto base_range = range_query(*idx, qd, eps, dist, in_turn, nullptr);
      REQUIRE(base_range.ok());
      computed += base_stats.distances_computed;
      row_order_queries += base_stats.row_order_candidates > 0;
      for (int threads : {1, 3}) {
        CAPTURE(threads);
        QueryStats st;
        auto knn = knn_query(*idx, qd, 10, dist, with_batch(in_turn, dist, threads), &st);
        REQUIRE(knn.ok());
        check_same_hits(*base, *knn);
        CHECK(st.distances_computed == base_stats.distances_computed);
        CHECK(st.dropped_by_lower_bound == base_stats.dropped_by_lower_bound);
        CHECK(st.row_order_candidates == base_stats.row_order_candidates);
        auto range = range_query(*idx, qd, eps, dist, with_batch(in_turn, dist, threads), nullptr);
        REQUIRE(range.ok());
        check_same_hits(*base_range, *range);
      }
      // batch_min_seconds: rounds that would be short in turn stay in turn
      // (never handed over at 1e9 s: the counts are those of in-turn rounds),
      // and the answers do not change either way.
      for (double min_seconds : {1e-12, 1e9}) {
        CAPTURE(min_seconds);
        QueryOptions o = with_batch(in_turn, dist, 3);
        o.batch_min_seconds = min_seconds;
        const auto batch = o.distance_batch;
        size_t& calls = min_seconds > 1 ? long_min_calls : short_min_calls;
        o.distance_batch = [&](std::span<const ClipId> clips, double abandon, std::span<double> out) {
          ++calls;
          batch(clips, abandon, out);
        };
        QueryStats st;
        auto knn = knn_query(*idx, qd, 10, dist, o, &st);
        REQUIRE(knn.ok());
        check_same_hits(*base, *knn);
        CHECK(st.distances_computed == base_stats.distances_computed);
        if (min_seconds > 1) CHECK(st.distances_abandoned == base_stats.distances_abandoned);
      }
    }
    CHECK(computed > 30 * QueryOptions::kRound);  // several rounds per query on average
    CHECK(row_order_queries > 5);
    CHECK(long_min_calls == 0);
    CHECK(short_min_calls > 0);
  }
}

TEST_CASE("batch_min_seconds between the extremes: rounds go to distance_batch by their size x measured cost") {
  // Each distance takes at least 20 us (a busy wait on the steady clock), so
  // a full round measures >= 16 x 20 us in turn: a threshold of 16 x 10 us
  // must hand rounds over, one of 16 x 20 us x 50 (16 ms, far above any
  // round even with the machine preempting the test) must not. A threshold
  // read in the wrong unit, a total taken for the mean or a round's size
  // left out fails one side or the other.
  const PointCloud cloud = make_cloud(3, 1500, 6, 15, Metric::kEuclidean);
  DriParams p;
  p.seed = 3;
  auto idx = build_dri(cloud.ids, cloud.pair(), p);
  REQUIRE(idx.ok());
  std::mt19937_64 rng(33);
  static constexpr double kCost = 20e-6;
  size_t low_calls = 0, high_calls = 0, rounds_beyond_two = 0;
  for (int t = 0; t < 6; ++t) {
    CAPTURE(t);
    const Point q = make_query(cloud, rng);
    const std::vector<float> qd = cloud.ref_dist(*idx, q);
    const QueryDistance exact = cloud.to(q);
    const QueryDistance slow = [&exact](ClipId c, double abandon) {
      const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(kCost);
      while (std::chrono::steady_clock::now() < until) {
      }
      return exact(c, abandon);
    };
    QueryOptions in_turn;
    QueryStats base_stats;
    auto base = knn_query(*idx, qd, 20, slow, in_turn, &base_stats);
    REQUIRE(base.ok());
    rounds_beyond_two += base_stats.distances_computed > 3 * QueryOptions::kRound;
    for (double min_seconds : {QueryOptions::kRound * kCost / 2, QueryOptions::kRound * kCost * 50}) {
      CAPTURE(min_seconds);
      QueryOptions o = in_turn;
      o.batch_min_seconds = min_seconds;
      size_t& calls = min_seconds < QueryOptions::kRound * kCost ? low_calls : high_calls;
      o.distance_batch = [&](std::span<const ClipId> clips, double abandon, std::span<double> out) {
        ++calls;
        for (size_t i = 0; i < clips.size(); ++i) out[i] = slow(clips[i], abandon);
      };
      auto knn = knn_query(*idx, qd, 20, slow, o, nullptr);
      REQUIRE(knn.ok());
      check_same_hits(*base, *knn);
    }
  }
  REQUIRE(rounds_beyond_two > 0);  // some queries have full rounds after their first two
  CHECK(low_calls > 0);
  CHECK(high_calls == 0);
}

TEST_CASE("The bounds pass split into parts (parallel_for, any order, on threads) answers and counts like one pass") {
  // Large enough for several parts (QueryOptions::kParallelRows), a cheap row
  // bound and a filter on some queries, both modes: everything that passes
  // through the split pass. Slack 1/2 is exact for squared Euclidean (see
  // above), so the hits must also be the brute-force ones: a part lost or
  // joined twice on both sides alike would still show there, and in the
  // one-way mode without a filter every row is counted once (a bound or a
  // distance), which checks the parts' dropped counts.
  const PointCloud cloud = make_cloud(5, QueryOptions::kParallelRows + 1500, 6, 25, Metric::kSquaredEuclidean);
  DriParams p;
  p.seed = 5;
  auto idx = build_dri(cloud.ids, cloud.pair(), p);
  REQUIRE(idx.ok());
  REQUIRE(idx->rows.size() >= QueryOptions::kParallelRows);
  const RefColumns cols = make_ref_columns(*idx);
  std::mt19937_64 rng(55);
  std::atomic<size_t> parts_run{0}, range_parts_run{0};
  std::atomic<bool> in_range{false};  // which query kind the parts below belong to
  uint64_t ub_recomputed = 0, ub_taken = 0, range_calls = 0;  // range hits accepted by their upper bound
  for (int t = 0; t < 12; ++t) {
    CAPTURE(t);
    const Point q = make_query(cloud, rng);
    const std::vector<float> qd = cloud.ref_dist(*idx, q);
    const QueryDistance dist = cloud.to(q);
    QueryOptions one_pass;
    one_pass.slack = 0.5;
    one_pass.columns = &cols;
    if (t % 2 == 0) one_pass.row_lower_bound = [&](size_t row) { return 0.8 * cloud.exact(q, idx->rows[row].clip); };
    if (t % 3 == 1) one_pass.filter = [](ClipId c) { return (c / 7) % 3 != 0; };
    QueryOptions split = one_pass;
    // Parts on three threads, each taking every third part from the end.
    split.parallel_for = [&](size_t parts, const std::function<void(size_t)>& fn) {
      std::vector<std::thread> pool;
      for (size_t w = 0; w < 3; ++w)
        pool.emplace_back([&, w] {
          for (size_t i = w; i < parts; i += 3) {
            fn(parts - 1 - i);
            ++(in_range ? range_parts_run : parts_run);
          }
        });
      for (auto& th : pool) th.join();
    };
    const std::vector<Hit> all = brute_force(cloud, *idx, q, one_pass);
    for (bool one_way : {false, true}) {
      for (size_t k : {size_t{1}, size_t{10}, size_t{50}}) {
        CAPTURE(one_way);
        CAPTURE(k);
        const auto run = one_way ? knn_query_one_way : knn_query;
        QueryStats a, b;
        auto base = run(*idx, qd, k, dist, one_pass, &a);
        auto got = run(*idx, qd, k, dist, split, &b);
        REQUIRE(base.ok());
        REQUIRE(got.ok());
        check_same_hits(*base, *got);
        check_same_hits(brute_knn(all, k), *got);
        CHECK(a.dropped_by_lower_bound == b.dropped_by_lower_bound);
        CHECK(a.dropped_by_sets == b.dropped_by_sets);
        CHECK(a.distances_computed == b.distances_computed);
        // Without sets or a filter, every row is dropped by a bound or gets its distance, once.
        if (one_way && !one_pass.filter) CHECK(b.dropped_by_lower_bound + b.distances_computed == idx->rows.size());
      }
      // Range at the radii of those k-NN answers (and one past every clip),
      // the distances also spread over threads, and UB-accepted hits taken
      // without their distance on some queries.
      for (size_t k : {size_t{1}, size_t{10}, size_t{400}, all.size()}) {
        CAPTURE(one_way);
        CAPTURE(k);
        const double eps = all[std::min(k, all.size()) - 1].distance;
        const auto run = one_way ? range_query_one_way : range_query;
        for (bool recompute : {true, false}) {
          CAPTURE(recompute);
          QueryOptions base_options = one_pass, split_options = with_batch(split, dist, 3);
          base_options.exact_distance_for_upper_bound_hits = split_options.exact_distance_for_upper_bound_hits =
              recompute;
          QueryStats a, b;
          auto base = run(*idx, qd, eps, dist, base_options, &a);
          in_range = true;
          auto got = run(*idx, qd, eps, dist, split_options, &b);
          in_range = false;
          ++range_calls;
          REQUIRE(base.ok());
          REQUIRE(got.ok());
          check_same_hits(*base, *got);
          CHECK(a.dropped_by_lower_bound == b.dropped_by_lower_bound);
          CHECK(a.dropped_by_sets == b.dropped_by_sets);
          CHECK(a.accepted_by_upper_bound == b.accepted_by_upper_bound);
          CHECK(a.distances_computed == b.distances_computed);
          CHECK(a.distances_abandoned == b.distances_abandoned);
          if (recompute) {
            const std::vector<Hit> want = brute_range(all, eps);
            REQUIRE(got->size() == want.size());
            for (size_t i = 0; i < want.size(); ++i) {
              CHECK((*got)[i].clip == want[i].clip);
              CHECK((*got)[i].distance == want[i].distance);
            }
            ub_recomputed += b.accepted_by_upper_bound;
            if (one_way && !one_pass.filter)
              CHECK(b.dropped_by_lower_bound + b.distances_computed == idx->rows.size());
          } else {
            // The same clips, those accepted by their upper bound at it (it ranks them).
            std::set<ClipId> want, have;
            for (const Hit& h : brute_range(all, eps)) want.insert(h.clip);
            for (const Hit& h : *got) {
              have.insert(h.clip);
              if (h.by_upper_bound) CHECK(h.distance >= cloud.exact(q, h.clip) - 1e-9);
              else CHECK(h.distance == cloud.exact(q, h.clip));
            }
            CHECK(have == want);
            ub_taken += b.accepted_by_upper_bound;
          }
        }
      }
    }
  }
  CHECK(parts_run.load() > 12 * 6 * 3);  // the split pass ran, in several parts per query
  CHECK(range_parts_run.load() >= 2 * range_calls);  // and range queries' too
  CHECK(ub_recomputed > 0);
  CHECK(ub_taken > 0);
}

TEST_CASE("Calibration on a metric needs no slack, and rejects bad targets") {
  const PointCloud cloud = make_cloud(7, 500, 5, 5, Metric::kEuclidean);
  auto idx = build_dri(cloud.ids, cloud.pair(), DriParams{});
  REQUIRE(idx.ok());
  auto cal = calibrate_slack(*idx, cloud.pair(), 1.0);
  REQUIRE(cal.ok());
  CHECK(cal->slack == 0);
  CHECK(cal->recall_at_zero == 1.0);
  CHECK(calibrate_slack(*idx, cloud.pair(), 0).status().IsInvalidArgument());
  CHECK(calibrate_slack(*idx, cloud.pair(), 1.5).status().IsInvalidArgument());
  SlackCalibrationOptions none;
  none.k = 0;
  CHECK(calibrate_slack(*idx, cloud.pair(), 0.9, none).status().IsInvalidArgument());
}

}  // namespace
}  // namespace mocapdb::index
