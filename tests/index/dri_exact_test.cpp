// With a metric distance and slack 0, every DRI / one-way answer must equal
// the brute-force answer exactly: same ids, same distances, ties by id.
#include <doctest/doctest.h>

#include <cstdint>
#include <limits>
#include <random>
#include <string>
#include <thread>

#include "engine/index/dri.h"
#include "engine/index/dri_query.h"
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

std::string describe(const std::vector<Hit>& hits) {
  std::string s;
  for (size_t i = 0; i < hits.size() && i < 12; ++i) s += std::to_string(hits[i].clip) + ":" + std::to_string(hits[i].distance) + " ";
  return s + (hits.size() > 12 ? "..." : "");
}

void require_same(const std::vector<Hit>& truth, const Result<std::vector<Hit>>& got, const char* what) {
  INFO(what);
  REQUIRE(got.ok());
  INFO("truth: " << describe(truth));
  INFO("got:   " << describe(*got));
  REQUIRE(got->size() == truth.size());
  for (size_t i = 0; i < truth.size(); ++i) {
    CHECK(got.value()[i].clip == truth[i].clip);
    CHECK(got.value()[i].distance == truth[i].distance);
    CHECK(got.value()[i].score == truth[i].score);
  }
}

// Radii that return roughly 0.5 %, 3 % and 15 % of the database, and 0.
std::vector<double> radii(const std::vector<Hit>& all) {
  std::vector<double> out{0};
  for (double f : {0.005, 0.03, 0.15}) out.push_back(all[static_cast<size_t>(f * static_cast<double>(all.size()))].distance);
  return out;
}

// Checks every query path against brute force for `queries` random queries
// (new points, and database clips excluded from their own answer).
// Every other query runs on a precomputed column copy (the database's path)
// with a prefetch hint that must only name indexed clips.
void check_queries(const PointCloud& cloud, const DriIndex& idx, uint64_t seed, size_t queries, bool integer = false) {
  std::mt19937_64 rng(seed * 7919 + 13);
  const RefColumns columns = make_ref_columns(idx);
  size_t hints = 0, bad_hints = 0, row_order_queries = 0;
  for (size_t t = 0; t < queries; ++t) {
    QueryOptions options;
    if (t % 4 >= 2) {  // k-NN tries row order after its first round:
      options.row_order_after = 1;  // taken (2, 3, 10, 11), or declined with candidates left (6, 7)
      options.row_order_min = t % 8 < 4 ? 0 : SIZE_MAX;
      if (t % 8 == 3) options.row_order_round = 7;  // several rounds in row order
    }
    if (t % 2 == 1) {
      options.columns = &columns;
      options.prefetch = [&](ClipId c, int stage) {
        ++hints;
        bad_hints += find_row(idx, c) == nullptr || stage < 0 || stage > 2;
      };
    }
    Point q;
    if (t % 3 == 2) {
      options.exclude = idx.rows[rng() % idx.rows.size()].clip;
      q = cloud.points.at(options.exclude);
    } else {
      q = make_query(cloud, rng, integer);
    }
    if (t % 5 == 4) options.filter = [](ClipId c) { return (c / 7) % 2 == 0; };
    INFO("query " << t << (options.filter ? " (filtered)" : "") << " exclude " << options.exclude);
    const std::vector<float> qd = cloud.ref_dist(idx, q);
    const std::vector<Hit> all = brute_force(cloud, idx, q, options);
    const QueryDistance dist = cloud.to(q);
    for (size_t k : {size_t{1}, size_t{5}, size_t{10}, size_t{40}}) {
      INFO("k = " << k);
      QueryStats st, st1;
      require_same(brute_knn(all, k), knn_query(idx, qd, k, dist, options, &st), "knn_query");
      require_same(brute_knn(all, k), knn_query_one_way(idx, qd, k, dist, options, &st1), "knn_query_one_way");
      // A metric at slack 0: the answers' check never fails.
      CHECK(st.references_missed + st1.references_missed == 0);
      CHECK(st.answer_slack_needed == 0);
      CHECK(st1.answer_slack_needed == 0);
      row_order_queries += (st.row_order_candidates > 0) + (st1.row_order_candidates > 0);
      require_same(brute_knn(all, k), knn_scan(idx, k, dist, options, nullptr), "knn_scan");
    }
    for (double eps : radii(all)) {
      INFO("eps = " << eps);
      QueryStats st, st1;
      require_same(brute_range(all, eps), range_query(idx, qd, eps, dist, options, &st), "range_query");
      require_same(brute_range(all, eps), range_query_one_way(idx, qd, eps, dist, options, &st1), "range_query_one_way");
      CHECK(st.references_missed + st1.references_missed == 0);
      CHECK(st.answer_slack_needed + st1.answer_slack_needed == 0);
      require_same(brute_range(all, eps), range_scan(idx, eps, dist, options, nullptr), "range_scan");
    }
  }
  CHECK(bad_hints == 0);
  if (queries >= 4) CHECK(hints > 0);
  if (queries >= 4) CHECK(row_order_queries > 0);
}

DriParams small_params(uint64_t seed) {
  DriParams p;
  p.references = 16;
  p.per_clip_refs = 4;
  p.cluster_sample = 24;
  p.sample_queries = 32;
  p.seed = seed;
  return p;
}

TEST_CASE("DRI range and k-NN equal brute force exactly with Euclidean and L1") {
  for (uint64_t seed = 1; seed <= 4; ++seed) {
    const Metric metric = seed % 2 ? Metric::kEuclidean : Metric::kL1;
    CAPTURE(seed);
    const PointCloud cloud = make_cloud(seed, 700, 8, 9, metric);
    auto idx = build_dri(cloud.ids, cloud.pair(), small_params(seed));
    REQUIRE(idx.ok());
    REQUIRE(check_invariants(*idx).ok());
    check_queries(cloud, *idx, seed, 12);
  }
}

TEST_CASE("A column copy that does not belong to the index is refused") {
  const PointCloud cloud = make_cloud(5, 300, 4, 5, Metric::kEuclidean);
  auto idx = build_dri(cloud.ids, cloud.pair(), small_params(5));
  REQUIRE(idx.ok());
  RefColumns columns = make_ref_columns(*idx);
  CHECK(columns.stride % RefColumns::kBlock == 0);
  CHECK(columns.stride >= columns.rows);
  CHECK(columns.ids.size() == idx->rows.size());
  for (size_t i = 0; i < columns.rows; ++i)
    for (size_t j = 0; j < columns.refs; ++j) REQUIRE(columns.dist[j * columns.stride + i] == idx->rows[i].ref_dist[j]);
  const Point q = cloud.points.at(idx->rows[0].clip);
  const std::vector<float> qd = cloud.ref_dist(*idx, q);
  REQUIRE(remove(*idx, idx->rows[1].clip).ok());  // the copy is now stale
  QueryOptions options;
  options.columns = &columns;
  auto knn = knn_query(*idx, qd, 5, cloud.to(q), options, nullptr);
  REQUIRE_FALSE(knn.ok());
  CHECK(knn.status().IsInvalidArgument());
  CHECK(knn.status().ToString().find("not made from this index") != std::string::npos);
  auto range = range_query_one_way(*idx, qd, 1.0, cloud.to(q), options, nullptr);
  CHECK(range.status().IsInvalidArgument());
  options.columns = nullptr;  // the index alone still answers
  CHECK(knn_query(*idx, qd, 5, cloud.to(q), options, nullptr).ok());
}

TEST_CASE("k-NN ties at the k-th distance are broken by clip id") {
  // Integer points under L1: many equal distances and duplicate points.
  for (uint64_t seed = 11; seed <= 13; ++seed) {
    CAPTURE(seed);
    const PointCloud cloud = make_cloud(seed, 500, 3, 4, Metric::kL1, /*integer=*/true);
    auto idx = build_dri(cloud.ids, cloud.pair(), small_params(seed));
    REQUIRE(idx.ok());
    check_queries(cloud, *idx, seed, 12, /*integer=*/true);
  }
}

TEST_CASE("Incremental inserts and removes answer exactly like a rebuilt index") {
  for (uint64_t seed = 21; seed <= 23; ++seed) {
    CAPTURE(seed);
    const PointCloud cloud = make_cloud(seed, 600, 6, 7, Metric::kEuclidean);
    const std::span<const ClipId> all(cloud.ids);
    auto built = build_dri(all.first(200), cloud.pair(), small_params(seed));
    REQUIRE(built.ok());
    DriIndex idx = std::move(built.value());
    std::mt19937_64 rng(seed);
    std::vector<ClipId> live(all.begin(), all.begin() + 200);
    for (size_t i = 200; i < all.size(); ++i) {
      const Point& p = cloud.points.at(all[i]);
      auto row = make_row(idx, all[i], cloud.ref_dist(idx, p));
      REQUIRE(row.ok());
      REQUIRE(insert(idx, std::move(row.value())).ok());
      live.push_back(all[i]);
      if (i % 3 == 0) {  // remove a random live clip; every third time a reference's clip
        ClipId victim = live[rng() % live.size()];
        if (i % 9 == 0) victim = idx.references[rng() % idx.references.size()].clip;
        if (auto it = std::find(live.begin(), live.end(), victim); it != live.end()) {
          REQUIRE(remove(idx, victim).ok());
          live.erase(it);
        }
      }
      if (i % 50 == 0) REQUIRE(check_invariants(idx).ok());
    }
    REQUIRE(check_invariants(idx).ok());
    CHECK(idx.rows.size() == live.size());
    CHECK(idx.inserted_since_build == 400);
    CHECK(std::any_of(idx.references.begin(), idx.references.end(), [](const Reference& r) { return !r.active; }));
    check_queries(cloud, idx, seed, 10);
    auto rebuilt = build_dri(live, cloud.pair(), small_params(seed + 100));
    REQUIRE(rebuilt.ok());
    check_queries(cloud, *rebuilt, seed, 10);
  }
}

TEST_CASE("UB-accepted hits without recomputation report a bound and the right ids") {
  const PointCloud cloud = make_cloud(31, 600, 4, 3, Metric::kEuclidean);
  auto idx = build_dri(cloud.ids, cloud.pair(), small_params(31));
  REQUIRE(idx.ok());
  std::mt19937_64 rng(31);
  uint64_t accepted = 0;
  for (int t = 0; t < 20; ++t) {
    const Point q = make_query(cloud, rng);
    const std::vector<Hit> all = brute_force(cloud, *idx, q);
    const double eps = all[all.size() / 4].distance;  // wide: upper bounds get to accept
    QueryOptions options;
    options.exact_distance_for_upper_bound_hits = false;
    QueryStats st;
    auto got = range_query(*idx, cloud.ref_dist(*idx, q), eps, cloud.to(q), options, &st);
    REQUIRE(got.ok());
    std::vector<Hit> truth = brute_range(all, eps);
    REQUIRE(got->size() == truth.size());
    for (const Hit& h : *got) {
      CHECK(h.distance <= eps);
      CHECK(h.distance >= cloud.exact(q, h.clip));
      CHECK(std::any_of(truth.begin(), truth.end(), [&](const Hit& t2) { return t2.clip == h.clip; }));
    }
    accepted += st.accepted_by_upper_bound;
    CHECK(st.distances_computed + st.accepted_by_upper_bound >= truth.size());
  }
  CHECK(accepted > 0);
}

TEST_CASE("The index prunes: k-NN computes few distances on clustered data") {
  const PointCloud cloud = make_cloud(41, 3000, 8, 30, Metric::kEuclidean);
  DriParams p;
  p.seed = 41;
  auto idx = build_dri(cloud.ids, cloud.pair(), p);
  REQUIRE(idx.ok());
  std::mt19937_64 rng(41);
  uint64_t computed = 0, by_sets = 0, one_way = 0;
  const int queries = 20;
  for (int t = 0; t < queries; ++t) {
    const Point q = make_query(cloud, rng);
    QueryStats st, st1;
    REQUIRE(knn_query(*idx, cloud.ref_dist(*idx, q), 10, cloud.to(q), {}, &st).ok());
    REQUIRE(knn_query_one_way(*idx, cloud.ref_dist(*idx, q), 10, cloud.to(q), {}, &st1).ok());
    CHECK(st.clips == 3000);
    CHECK(st.dropped_by_sets + st.dropped_by_lower_bound + st.distances_computed <= st.clips);
    computed += st.distances_computed;
    QueryStats sr;  // a range query returning ~10 clips: the sets do drop clips
    const auto all = testing::brute_force(cloud, *idx, q);
    REQUIRE(range_query(*idx, cloud.ref_dist(*idx, q), all[10].distance, cloud.to(q), {}, &sr).ok());
    by_sets += sr.dropped_by_sets;
    one_way += st1.distances_computed;
  }
  MESSAGE("k-NN(10) over 3000 clustered points: DRI " << computed / queries << " distances/query, one-way "
          << one_way / queries << "; range(~10 hits) dropped by sets " << by_sets / queries);
  CHECK(computed / queries < 3000 / 10);
  // Two-stage bounds (M_s, then all M) prune as well as the one-way index.
  CHECK(computed <= one_way + one_way / 20);
  CHECK(by_sets > 0);
}

TEST_CASE("A caller's per-row lower bound keeps the exact answers and saves distances") {
  const PointCloud cloud = make_cloud(43, 2000, 6, 20, Metric::kEuclidean);
  DriParams p;
  p.seed = 43;
  auto idx = build_dri(cloud.ids, cloud.pair(), p);
  REQUIRE(idx.ok());
  std::mt19937_64 rng(43);
  uint64_t plain = 0, bounded = 0;
  for (int t = 0; t < 20; ++t) {
    const Point q = make_query(cloud, rng);
    const std::vector<float> qd = cloud.ref_dist(*idx, q);
    const auto all = brute_force(cloud, *idx, q);
    QueryOptions with_bound;
    // A valid, non-trivial bound: 90 % of the true distance (a bound that
    // was too high would drop true answers and fail the comparisons).
    with_bound.row_lower_bound = [&](size_t row) { return 0.9 * cloud.exact(q, idx->rows[row].clip); };
    QueryStats st0, st1;
    require_same(brute_knn(all, 10), knn_query(*idx, qd, 10, cloud.to(q), {}, &st0), "knn plain");
    require_same(brute_knn(all, 10), knn_query(*idx, qd, 10, cloud.to(q), with_bound, &st1), "knn bounded");
    const double eps = all[12].distance;
    QueryStats sr0, sr1;
    require_same(brute_range(all, eps), range_query(*idx, qd, eps, cloud.to(q), {}, &sr0), "range plain");
    require_same(brute_range(all, eps), range_query(*idx, qd, eps, cloud.to(q), with_bound, &sr1), "range bounded");
    CHECK(sr1.distances_computed <= sr0.distances_computed);
    plain += st0.distances_computed + sr0.distances_computed;
    bounded += st1.distances_computed + sr1.distances_computed;
  }
  MESSAGE("distances with / without the per-row bound: " << bounded << " / " << plain);
  CHECK(bounded < plain);
}

TEST_CASE("Hub reduction: k-NN by max(d - w r, (1 - w) d) is exact on every path") {
  // Random radii (some rows unmeasured: the fill stands in), weights from 0
  // to nearly 1, with and without the column copy, a caller's row bound and
  // a batch evaluator.
  for (uint64_t seed = 61; seed <= 64; ++seed) {
    CAPTURE(seed);
    const PointCloud cloud = make_cloud(seed, 800, 6, 9, seed % 2 ? Metric::kEuclidean : Metric::kL1);
    auto built = build_dri(cloud.ids, cloud.pair(), small_params(seed));
    REQUIRE(built.ok());
    DriIndex& idx = *built;
    std::mt19937_64 rng(seed);
    // Half the radii below the near neighbours' distances (d - w r decides),
    // half up to twice the scale (the (1 - w) d floor decides).
    std::uniform_real_distribution<float> small(0.0f, 0.2f * static_cast<float>(idx.scale));
    std::uniform_real_distribution<float> large(0.0f, 2.0f * static_cast<float>(idx.scale));
    for (ClipRow& row : idx.rows) row.hub_radius = rng() % 7 == 0 ? -1.0f : rng() % 2 ? small(rng) : large(rng);
    idx.hub_neighbors = 10;
    idx.hub_fill = static_cast<float>(idx.scale);
    const RefColumns columns = make_ref_columns(idx);
    for (size_t i = 0; i < columns.rows; ++i) REQUIRE(columns.hub[i] == static_cast<float>(hub_radius(idx, idx.rows[i])));
    uint64_t reordered = 0, row_order_queries = 0;
    for (int t = 0; t < 12; ++t) {
      const Point q = make_query(cloud, rng);
      const std::vector<float> qd = cloud.ref_dist(idx, q);
      const QueryDistance dist = cloud.to(q);
      for (double w : {0.0, 0.25, 0.6, 0.95}) {
        QueryOptions options;
        options.hub_weight = w;
        if (t % 2) options.columns = &columns;
        if (t % 3 == 1) options.row_lower_bound = [&](size_t row) { return 0.9 * cloud.exact(q, idx.rows[row].clip); };
        if (t % 4 == 3)
          options.distance_batch = [&](std::span<const ClipId> clips, double abandon, std::span<double> out) {
            for (size_t i = 0; i < clips.size(); ++i) out[i] = dist(clips[i], abandon);
          };
        if (t % 6 >= 3) {  // row order after the first round, with every option mix above
          options.row_order_after = 1;
          options.row_order_min = 0;
        }
        const std::vector<Hit> all = brute_force(cloud, idx, q, options);
        INFO("query " << t << " w " << w);
        for (size_t k : {size_t{1}, size_t{10}, size_t{60}}) {
          INFO("k = " << k);
          QueryStats st;
          require_same(brute_knn(all, k), knn_query(idx, qd, k, dist, options, &st), "knn_query");
          row_order_queries += st.row_order_candidates > 0;
          require_same(brute_knn(all, k), knn_query_one_way(idx, qd, k, dist, options, nullptr), "knn_query_one_way");
          require_same(brute_knn(all, k), knn_scan(idx, k, dist, options, nullptr), "knn_scan");
        }
        if (w > 0) {
          QueryOptions plain;
          reordered += brute_force(cloud, idx, q, plain)[0].clip != all[0].clip;
        }
        // Range queries ignore the weight: plain distances, plain order.
        const double eps = all[all.size() / 50].distance;
        QueryOptions plain = options;
        plain.hub_weight = 0;
        require_same(brute_range(brute_force(cloud, idx, q, plain), eps), range_query(idx, qd, eps, dist, options, nullptr),
                     "range_query");
      }
    }
    CHECK(reordered > 0);  // the weights do change answers
    CHECK(row_order_queries > 0);
  }
  const PointCloud cloud = make_cloud(5, 200, 4, 5, Metric::kEuclidean);
  auto idx = build_dri(cloud.ids, cloud.pair(), small_params(5));
  REQUIRE(idx.ok());
  const Point q = cloud.points.at(idx->rows[0].clip);
  for (double w : {-0.5, 1.0, 2.0, std::numeric_limits<double>::quiet_NaN()}) {
    QueryOptions bad;
    bad.hub_weight = w;
    CHECK(knn_query(*idx, cloud.ref_dist(*idx, q), 5, cloud.to(q), bad, nullptr).status().IsInvalidArgument());
    CHECK(knn_scan(*idx, 5, cloud.to(q), bad, nullptr).status().IsInvalidArgument());
  }
}

}  // namespace
}  // namespace mocapdb::index

namespace mocapdb::index {
namespace {

TEST_CASE("Hub reduction: exact score ties at the k-th place are broken by clip id on every path") {
  // Integer points under L1 and radii in {0, 2, 4, 6}: with w = 0.5 and 0.25
  // every offset and every (1 - w) d is exact in binary, so many clips tie
  // on their score exactly, at the abandoning threshold and the radius.
  for (uint64_t seed = 71; seed <= 73; ++seed) {
    CAPTURE(seed);
    const PointCloud cloud = make_cloud(seed, 500, 3, 4, Metric::kL1, /*integer=*/true);
    auto built = build_dri(cloud.ids, cloud.pair(), small_params(seed));
    REQUIRE(built.ok());
    DriIndex& idx = *built;
    std::mt19937_64 rng(seed);
    for (ClipRow& row : idx.rows) row.hub_radius = static_cast<float>(2 * (rng() % 4));
    idx.hub_neighbors = 10;
    idx.hub_fill = 2;
    const RefColumns columns = make_ref_columns(idx);
    size_t tied = 0;
    for (int t = 0; t < 12; ++t) {
      const Point q = make_query(cloud, rng, /*integer=*/true);
      const std::vector<float> qd = cloud.ref_dist(idx, q);
      const QueryDistance dist = cloud.to(q);
      for (double w : {0.25, 0.5}) {
        QueryOptions options;
        options.hub_weight = w;
        if (t % 2) options.columns = &columns;
        const std::vector<Hit> all = brute_force(cloud, idx, q, options);
        INFO("query " << t << " w " << w);
        for (size_t k : {size_t{1}, size_t{5}, size_t{20}}) {
          INFO("k = " << k);
          tied += k < all.size() && all[k].score == all[k - 1].score;
          require_same(brute_knn(all, k), knn_query(idx, qd, k, dist, options, nullptr), "knn_query");
          require_same(brute_knn(all, k), knn_query_one_way(idx, qd, k, dist, options, nullptr), "knn_query_one_way");
          require_same(brute_knn(all, k), knn_scan(idx, k, dist, options, nullptr), "knn_scan");
        }
      }
    }
    CHECK(tied > 10);  // the ties this test is about do happen
  }
}

TEST_CASE("Concurrent queries on one index give the single-threaded answers") {
  const testing::PointCloud cloud = testing::make_cloud(51, 1500, 6, 12, testing::Metric::kEuclidean);
  auto idx = build_dri(cloud.ids, cloud.pair(), DriParams{});
  REQUIRE(idx.ok());
  std::mt19937_64 rng(51);
  std::vector<testing::Point> queries;
  for (int t = 0; t < 16; ++t) queries.push_back(testing::make_query(cloud, rng));
  auto answer = [&](const testing::Point& q) {
    return *knn_query(*idx, cloud.ref_dist(*idx, q), 10, cloud.to(q), {}, nullptr);
  };
  std::vector<std::vector<Hit>> expected, got(queries.size());
  for (const auto& q : queries) expected.push_back(answer(q));
  std::vector<std::thread> threads;
  for (size_t th = 0; th < 2; ++th) {
    threads.emplace_back([&, th] {
      for (size_t t = th; t < queries.size(); t += 2) got[t] = answer(queries[t]);
    });
  }
  for (auto& th : threads) th.join();
  for (size_t t = 0; t < queries.size(); ++t) {
    REQUIRE(got[t].size() == expected[t].size());
    for (size_t i = 0; i < got[t].size(); ++i) {
      CHECK(got[t][i].clip == expected[t][i].clip);
      CHECK(got[t][i].distance == expected[t][i].distance);
    }
  }
}

}  // namespace
}  // namespace mocapdb::index
