// The exact scans equal the naive scans exactly (ids and distances), for
// every distance, cascade, thread count, mask and exclude_id.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <thread>
#include <vector>

#include "distance/distance_test_util.h"
#include "engine/distance/cascade.h"
#include "engine/distance/lower_bounds.h"
#include "engine/distance/scan.h"
#include "engine/distance/sequence_set.h"

namespace mocapdb::distance {
namespace {

using testing::OwnedSeq;
using testing::random_walk;

constexpr uint32_t kDims = 8;

// n random walks of 20-80 frames; every 17th is a duplicate of the previous
// one under a new id, so ties at the k-th distance occur.
SequenceSet make_set(std::mt19937_64& rng, size_t n, const DistanceParams& p,
                     std::vector<OwnedSeq>* keep) {
  std::uniform_int_distribution<uint32_t> len(20, 80);
  SequenceSet set(kDims);
  for (size_t i = 0; i < n; ++i) {
    if (i % 17 == 16) {
      keep->push_back(keep->back());
    } else {
      keep->push_back(random_walk(rng, len(rng), kDims));
    }
  }
  for (size_t i = 0; i < n; ++i) {
    const SeqView v = (*keep)[i].view();
    REQUIRE(set.checked_add(1000 + 7 * i, v, summarize(v, p)).ok());
  }
  return set;
}

void check_same(const std::vector<ScanHit>& got, const std::vector<ScanHit>& want) {
  REQUIRE(got.size() == want.size());
  for (size_t i = 0; i < got.size(); ++i) {
    INFO("rank ", i);
    CHECK(got[i].id == want[i].id);
    CHECK(got[i].distance == want[i].distance);  // bit for bit
    CHECK(got[i].score == want[i].score);
  }
}

TEST_CASE("knn_scan and range_scan equal the naive scans") {
  std::mt19937_64 rng(2024);
  // The four kinds, then DTW with an ERP term (its bound joins the cascade's).
  for (int variant_kind = 0; variant_kind < 5; ++variant_kind) {
    const DistanceKind kind = variant_kind == 4 ? DistanceKind::kDtw : static_cast<DistanceKind>(variant_kind);
    DistanceParams p;
    p.kind = kind;
    if (variant_kind == 4) p.erp_weight = 0.5, p.erp_scale = 0.3;
    std::vector<OwnedSeq> store;
    const SequenceSet set = make_set(rng, kind == DistanceKind::kDtw ? 300 : 150, p, &store);
    std::vector<uint8_t> mask(set.size());
    for (size_t i = 0; i < mask.size(); ++i) mask[i] = (i * 2654435761u) % 3 != 0;
    for (int query = 0; query < 6; ++query) {
      // Queries: fresh walks, and stored sequences (exclude_id tests).
      const OwnedSeq fresh = random_walk(rng, 15 + 13 * query, kDims);
      const bool stored = query % 2 == 1;
      const size_t self = (query * 37) % set.size();
      const SeqView q = stored ? set.view(self) : fresh.view();
      for (int variant = 0; variant < 8; ++variant) {
        ScanOptions o;
        o.threads = 1 + variant % 2;
        o.mask = variant & 2 ? &mask : nullptr;
        o.exclude_id = stored ? set.id(self) : UINT64_MAX;
        o.cascade = static_cast<BoundCascade>((variant / 2) % 4);  // every BoundCascade
        o.order = variant >= 4        ? ScanOptions::VisitOrder::kByLowerBound
                  : variant % 4 == 0 ? ScanOptions::VisitOrder::kAuto
                                     : ScanOptions::VisitOrder::kAsStored;
        INFO(distance_name(kind), " erp term ", p.erp_factor(), " query ", query, " variant ", variant);
        for (size_t k : {size_t{1}, size_t{10}, size_t{1000}}) {
          ScanStats fast, slow;
          const auto want = naive_knn_scan(set, q, k, p, o, &slow);
          ScanOptions one_thread = o;
          one_thread.threads = 1;
          check_same(naive_knn_scan(set, q, k, p, one_thread, nullptr), want);
          const auto got = knn_scan(set, q, k, p, o, &fast);
          check_same(got, want);
          CHECK(fast.candidates == slow.candidates);
          CHECK(fast.pruned_by_lower_bound + fast.distances_computed == fast.candidates);
          CHECK(fast.distances_abandoned <= fast.distances_computed);
          if (k == 10 && kind == DistanceKind::kDtw) CHECK(fast.cells < slow.cells);
        }
        const auto ten = naive_knn_scan(set, q, 10, p, o, nullptr);
        REQUIRE(ten.size() == 10);
        for (double eps : {0.0, ten[0].distance, ten[9].distance, ten[9].distance * 1.5}) {
          check_same(range_scan(set, q, eps, p, o, nullptr), naive_range_scan(set, q, eps, p, o, nullptr));
        }
      }
    }
  }
}

TEST_CASE("a stored clip whose distance overflows to +inf is no k-NN answer of either scan") {
  std::mt19937_64 rng(5);
  std::vector<OwnedSeq> store;
  DistanceParams p;
  const SequenceSet small = make_set(rng, 2, p, &store);
  OwnedSeq huge = random_walk(rng, 30, kDims);
  for (float& v : huge.data) v = 3e19f;  // finite, but its squared frame costs pass float's range
  SequenceSet set(kDims);
  for (size_t i = 0; i < small.size(); ++i) REQUIRE(set.checked_add(small.id(i), small.view(i), summarize(small.view(i), p)).ok());
  REQUIRE(set.checked_add(77, huge.view(), summarize(huge.view(), p)).ok());
  const OwnedSeq q = random_walk(rng, 25, kDims);
  ScanOptions o;
  const auto want = naive_knn_scan(set, q.view(), 3, p, o, nullptr);
  CHECK(want.size() == 2);
  check_same(knn_scan(set, q.view(), 3, p, o, nullptr), want);
}

TEST_CASE("A caller's parallel_for runs the scans' tasks: the same answers in any order, on any threads") {
  std::mt19937_64 rng(77);
  DistanceParams p;
  std::vector<OwnedSeq> store;
  const SequenceSet set = make_set(rng, 400, p, &store);
  size_t calls = 0, max_tasks = 0;
  // Tasks in reverse order on the calling thread (a helper that never
  // joined: the last task claims every block), or each on its own thread.
  const auto reversed = [&](size_t tasks, const std::function<void(size_t)>& fn) {
    ++calls;
    max_tasks = std::max(max_tasks, tasks);
    for (size_t t = tasks; t-- > 0;) fn(t);
  };
  const auto threaded = [&](size_t tasks, const std::function<void(size_t)>& fn) {
    ++calls;
    std::vector<std::thread> running;
    for (size_t t = 0; t < tasks; ++t) running.emplace_back(fn, t);
    for (auto& t : running) t.join();
  };
  for (int query = 0; query < 4; ++query) {
    const OwnedSeq fresh = random_walk(rng, 20 + 11 * query, kDims);
    for (int variant = 0; variant < 2; ++variant) {
      INFO("query ", query, " variant ", variant);
      ScanOptions o;
      o.threads = 3;
      o.parallel_for = variant == 0 ? std::function<void(size_t, const std::function<void(size_t)>&)>(reversed)
                                    : std::function<void(size_t, const std::function<void(size_t)>&)>(threaded);
      for (size_t k : {size_t{1}, size_t{10}}) {
        ScanStats st;
        check_same(knn_scan(set, fresh.view(), k, p, o, &st), naive_knn_scan(set, fresh.view(), k, p, {}, nullptr));
        CHECK(st.pruned_by_lower_bound + st.distances_computed == set.size());
      }
      const auto ten = naive_knn_scan(set, fresh.view(), 10, p, {}, nullptr);
      check_same(range_scan(set, fresh.view(), ten[9].distance, p, o, nullptr),
                 naive_range_scan(set, fresh.view(), ten[9].distance, p, {}, nullptr));
      check_same(naive_knn_scan(set, fresh.view(), 10, p, o, nullptr), ten);
    }
  }
  CHECK(calls > 0);
  CHECK(max_tasks == 3);  // one task per thread of ScanOptions::threads
}

TEST_CASE("Hub reduction: knn_scan by max(d - w hub, (1 - w) d) equals the naive scan and a plain re-ranking") {
  std::mt19937_64 rng(77);
  for (DistanceKind kind : {DistanceKind::kDtw, DistanceKind::kErp, DistanceKind::kEuclidean}) {
    DistanceParams p;
    p.kind = kind;
    std::vector<OwnedSeq> store;
    const SequenceSet set = make_set(rng, 200, p, &store);
    // Radii on the scale of the distances themselves.
    const OwnedSeq probe = random_walk(rng, 40, kDims);
    const auto plain_all = naive_knn_scan(set, probe.view(), set.size(), p, ScanOptions{}, nullptr);
    std::uniform_real_distribution<float> radius(0.0f, static_cast<float>(plain_all[plain_all.size() / 2].distance));
    std::vector<float> hub(set.size());
    for (float& h : hub) h = radius(rng);
    size_t reordered = 0;
    for (int query = 0; query < 4; ++query) {
      const OwnedSeq fresh = random_walk(rng, 20 + 11 * query, kDims);
      for (double w : {0.5, 0.9}) {
        // The oracle of the oracle: every plain distance, re-ranked by score.
        auto ranked = naive_knn_scan(set, fresh.view(), set.size(), p, ScanOptions{}, nullptr);
        for (ScanHit& h : ranked) h.score = std::max(h.distance - w * hub[(h.id - 1000) / 7], (1 - w) * h.distance);
        std::sort(ranked.begin(), ranked.end(),
                  [](const ScanHit& a, const ScanHit& b) { return a.score != b.score ? a.score < b.score : a.id < b.id; });
        for (int variant = 0; variant < 6; ++variant) {
          ScanOptions o;
          o.threads = 1 + variant % 2;
          o.cascade = static_cast<BoundCascade>((variant / 2) % 4);
          o.order = variant >= 4 ? ScanOptions::VisitOrder::kByLowerBound : ScanOptions::VisitOrder::kAuto;
          o.hub = &hub;
          o.hub_weight = w;
          INFO(distance_name(kind), " query ", query, " w ", w, " variant ", variant);
          for (size_t k : {size_t{1}, size_t{10}, size_t{60}}) {
            std::vector<ScanHit> want(ranked.begin(), ranked.begin() + static_cast<std::ptrdiff_t>(k));
            check_same(naive_knn_scan(set, fresh.view(), k, p, o, nullptr), want);
            check_same(knn_scan(set, fresh.view(), k, p, o, nullptr), want);
          }
          // Range scans ignore the hub: plain distances.
          const double eps = ranked[5].distance;
          check_same(range_scan(set, fresh.view(), eps, p, o, nullptr),
                     naive_range_scan(set, fresh.view(), eps, p, ScanOptions{}, nullptr));
        }
        const auto plain = naive_knn_scan(set, fresh.view(), 10, p, ScanOptions{}, nullptr);
        for (size_t i = 0; i < 10; ++i) reordered += plain[i].id != ranked[i].id;
      }
    }
    CHECK(reordered > 0);
  }
}

TEST_CASE("scans stay exact when stored summaries were built with other bands") {
  std::mt19937_64 rng(77);
  std::uniform_int_distribution<uint32_t> len(20, 40);
  std::vector<OwnedSeq> store;
  SequenceSet set(kDims);
  const double summary_bands[] = {0.0, 0.1, 0.3};
  for (size_t i = 0; i < 200; ++i) store.push_back(random_walk(rng, len(rng), kDims));
  for (size_t i = 0; i < store.size(); ++i) {
    DistanceParams sp;
    sp.band = summary_bands[i % 3];
    set.add(i, store[i].view(), summarize(store[i].view(), sp));
  }
  for (double band : {0.05, 0.1, 0.2}) {
    DistanceParams p;
    p.band = band;
    for (int query = 0; query < 5; ++query) {
      const OwnedSeq q = random_walk(rng, 10 + 9 * query, kDims);
      ScanOptions o;
      o.threads = 2;
      for (BoundCascade c : {BoundCascade::kKimKeogh, BoundCascade::kKimKeoghImproved, BoundCascade::kKeogh}) {
        o.cascade = c;
        check_same(knn_scan(set, q.view(), 7, p, o, nullptr), naive_knn_scan(set, q.view(), 7, p, o, nullptr));
      }
    }
  }
}

TEST_CASE("kKeogh skips LB_Kim: it prunes a subset of what kKimKeogh prunes, and fewer where LB_Kim is the tighter bound") {
  // Ramps: the query and the first stored sequence fall from 10 to 0, the
  // others rise from 0 to 10. With the full band every envelope box spans
  // [0, 10], so LB_Keogh of the query against a rising ramp is 0, while LB_Kim
  // (first and last cells, 10 apart) exceeds the falling ramp's distance.
  auto ramp = [](bool rising, uint32_t frames, float wobble) {
    OwnedSeq r{std::vector<float>(static_cast<size_t>(frames) * kDims), frames, kDims};
    for (uint32_t t = 0; t < frames; ++t) {
      const float x = 10.0f * static_cast<float>(t) / static_cast<float>(frames - 1);
      for (uint32_t k = 0; k < kDims; ++k)
        r.data[static_cast<size_t>(t) * kDims + k] = (rising ? x : 10.0f - x) + wobble * static_cast<float>(k % 3);
    }
    return r;
  };
  DistanceParams p;
  p.band = 1.0;
  SequenceSet set(kDims);
  std::vector<OwnedSeq> store;
  store.push_back(ramp(false, 40, 0.01f));
  for (int i = 0; i < 30; ++i) store.push_back(ramp(true, 30 + i, 0.02f * static_cast<float>(i)));
  for (size_t i = 0; i < store.size(); ++i) set.add(i, store[i].view(), summarize(store[i].view(), p));
  const OwnedSeq q = ramp(false, 35, 0.0f);
  ScanOptions o;
  o.threads = 1;
  o.order = ScanOptions::VisitOrder::kAsStored;
  ScanStats with_kim, without;
  o.cascade = BoundCascade::kKimKeogh;
  const auto a = knn_scan(set, q.view(), 1, p, o, &with_kim);
  o.cascade = BoundCascade::kKeogh;
  const auto b = knn_scan(set, q.view(), 1, p, o, &without);
  check_same(b, a);
  REQUIRE(a.size() == 1);
  CHECK(a[0].id == 0);
  CHECK(with_kim.pruned_by_lower_bound == 30);  // every rising ramp, by LB_Kim
  CHECK(without.pruned_by_lower_bound < with_kim.pruned_by_lower_bound);
  CHECK(without.distances_computed > with_kim.distances_computed);
}

TEST_CASE("Cascade::endpoint_bounds_block equals endpoint_bound with missing entries and short queries; without sums it is LB_Kim") {
  std::mt19937_64 rng(31);
  DistanceParams p;
  p.band = 0.1;
  p.erp_weight = 0.5;
  p.erp_scale = 0.3;
  std::vector<OwnedSeq> keep;
  const SequenceSet set = make_set(rng, 21, p, &keep);
  // Entry e holds set position e - e / 5 - 1 ... every fifth entry (0, 5, ...) is missing.
  EndpointTable with_sums(kDims, /*with_sums=*/true), without(kDims);
  std::vector<size_t> pos_of_entry;
  for (size_t i = 0; i < set.size(); ++i) {
    if (with_sums.size() % 5 == 0) {
      with_sums.append_missing();
      without.append_missing();
      pos_of_entry.push_back(SIZE_MAX);
    }
    with_sums.append(set.view(i), set.frame_sum(i), set.norm_sum(i));
    without.append(set.view(i));
    pos_of_entry.push_back(i);
  }
  for (uint32_t frames : {1u, 2u, 3u, 4u, 5u, 17u}) {
    CAPTURE(frames);
    const OwnedSeq q = random_walk(rng, frames, kDims);
    const Cascade cascade(set, q.view(), p, BoundCascade::kKeogh);
    for (size_t b = 0; b < with_sums.blocks(); ++b) {
      double block[EndpointTable::kLanes], kim_only[EndpointTable::kLanes];
      cascade.endpoint_bounds_block(with_sums, b, block);
      cascade.endpoint_bounds_block(without, b, kim_only);
      for (size_t l = 0; l < EndpointTable::kLanes; ++l) {
        const size_t entry = b * EndpointTable::kLanes + l;
        CAPTURE(entry);
        if (entry >= with_sums.size() || pos_of_entry[entry] == SIZE_MAX) {
          CHECK(block[l] == kInfinity);
          CHECK(kim_only[l] == kInfinity);
          continue;
        }
        CHECK(block[l] == cascade.endpoint_bound(with_sums, entry, pos_of_entry[entry]));
        CHECK(kim_only[l] == std::sqrt(lb_kim_sq(q.view(), set.view(pos_of_entry[entry]))) * (1 - 1e-6));
      }
    }
  }
}

TEST_CASE("Cascade::endpoint_bound: LB_Kim from the table plus the ERP term's sums bound, never above the distance") {
  std::mt19937_64 rng(29);
  for (const double weight : {0.0, 0.5, 2.0}) {
    CAPTURE(weight);
    DistanceParams p;
    p.band = 0.1;
    p.erp_weight = weight;
    p.erp_scale = weight > 0 ? 0.3 : 0.0;
    std::vector<OwnedSeq> keep;
    const SequenceSet set = make_set(rng, 60, p, &keep);
    // The table in reverse order of the set: the bound takes the entry and
    // the set position separately.
    EndpointTable table(kDims), with_sums(kDims, /*with_sums=*/true);
    for (size_t i = set.size(); i-- > 0;) {
      table.append(set.view(i));
      with_sums.append(set.view(i), set.frame_sum(i), set.norm_sum(i));
    }
    Workspace ws;
    size_t above_kim = 0, pairs = 0;
    for (int t = 0; t < 12; ++t) {
      const OwnedSeq q = random_walk(rng, 20 + 5 * static_cast<uint32_t>(t), kDims);
      const Cascade cascade(set, q.view(), p, BoundCascade::kKeogh);
      for (size_t i = 0; i < set.size(); ++i) {
        CAPTURE(i);
        const size_t entry = set.size() - 1 - i;
        const double kim = std::sqrt(lb_kim_sq(q.view(), set.view(i))) * (1 - 1e-6);
        const double bound = cascade.endpoint_bound(table, entry, i);
        const double d = compute(q.view(), set.view(i), p, kInfinity, ws);
        CHECK(bound <= d);
        CHECK(bound >= kim);
        if (weight == 0) CHECK(bound == kim);
        // A block of the table with sums: the same bound, bit for bit.
        double block[EndpointTable::kLanes];
        cascade.endpoint_bounds_block(with_sums, entry / EndpointTable::kLanes, block);
        CHECK(block[entry % EndpointTable::kLanes] == bound);
        above_kim += bound > kim * (1 + 1e-3);
        ++pairs;
      }
    }
    // With the term the ERP part adds to (nearly) every pair's bound.
    if (weight > 0) CHECK(above_kim > pairs * 9 / 10);
  }
}

TEST_CASE("knn_scan: exclude_id, masks and ties behave as documented") {
  std::mt19937_64 rng(11);
  DistanceParams p;
  std::vector<OwnedSeq> store;
  const SequenceSet set = make_set(rng, 120, p, &store);
  ScanOptions o;
  o.threads = 2;
  // A stored sequence finds itself at distance 0 unless excluded.
  const auto with_self = knn_scan(set, set.view(16), 3, p, o, nullptr);
  REQUIRE(with_self.size() == 3);
  // Index 16 duplicates index 15: both at distance 0, smaller id first.
  CHECK(with_self[0].distance == 0.0);
  CHECK(with_self[1].distance == 0.0);
  CHECK(with_self[0].id == set.id(15));
  CHECK(with_self[1].id == set.id(16));
  o.exclude_id = set.id(16);
  const auto without = knn_scan(set, set.view(16), 3, p, o, nullptr);
  CHECK(without[0].id == set.id(15));
  for (const ScanHit& h : without) CHECK(h.id != set.id(16));
  // A mask with nothing eligible gives no hits; a short mask counts as ineligible.
  std::vector<uint8_t> none(set.size(), 0), short_mask(10, 1);
  o.mask = &none;
  CHECK(knn_scan(set, set.view(0), 5, p, o, nullptr).empty());
  o.mask = &short_mask;
  o.exclude_id = UINT64_MAX;
  ScanStats st;
  CHECK(knn_scan(set, set.view(0), 50, p, o, &st).size() == 10);
  CHECK(st.candidates == 10);
  // Degenerate calls.
  CHECK(knn_scan(set, set.view(0), 0, p, o, nullptr).empty());
  const std::vector<float> other_dims(3 * 4, 0.0f);
  CHECK(knn_scan(set, SeqView{other_dims.data(), 3, 4}, 5, p, o, nullptr).empty());
  CHECK(range_scan(set, set.view(0), -1.0, p, o, nullptr).empty());
  CHECK(knn_scan(set, SeqView{other_dims.data(), 0, kDims}, 5, p, o, nullptr).empty());
  std::vector<float> nan_query(2 * kDims, 0.0f);
  nan_query[3] = std::numeric_limits<float>::quiet_NaN();
  CHECK(knn_scan(set, SeqView{nan_query.data(), 2, kDims}, 5, p, o, nullptr).empty());
  CHECK(naive_knn_scan(set, SeqView{nan_query.data(), 2, kDims}, 5, p, o, nullptr).empty());
  // compute() refuses mismatched shapes instead of reading out of bounds.
  Workspace ws;
  CHECK(compute(set.view(0), SeqView{other_dims.data(), 3, 4}, p, kInfinity, ws) == kInfinity);
  CHECK(compute(set.view(0), SeqView{other_dims.data(), 0, kDims}, p, kInfinity, ws) == kInfinity);
}

TEST_CASE("SequenceSet stores copies contiguously and rejects bad input clearly") {
  std::mt19937_64 rng(1);
  DistanceParams p;
  SequenceSet set(kDims);
  OwnedSeq a = random_walk(rng, 5, kDims);
  const SeqSummary given = summarize(a.view(), p);
  set.add(42, a.view(), given);
  const float first = a.data[0];
  a.data[0] = 1e9f;  // the set holds its own copy
  CHECK(set.view(0).data[0] == first);
  // The envelope lives in the block after the frames; the summary keeps the rest.
  CHECK(std::equal(given.upper.begin(), given.upper.end(), set.upper(0)));
  CHECK(std::equal(given.lower.begin(), given.lower.end(), set.lower(0)));
  CHECK(set.upper(0) == set.view(0).data + 5 * kDims);
  CHECK(set.envelope_radius(0) == given.envelope_radius);
  CHECK(std::equal(given.frame_sum.begin(), given.frame_sum.end(), set.frame_sum(0)));
  CHECK(set.norm_sum(0) == given.norm_sum);
  const SeqSummary back = set.full_summary(0);
  CHECK(back.frame_sum == given.frame_sum);
  CHECK(back.norm_sum == given.norm_sum);
  CHECK(back.upper == given.upper);
  CHECK(back.lower == given.lower);
  CHECK(back.envelope_radius == given.envelope_radius);
  CHECK(set.id(0) == 42);
  CHECK(set.view(0).frames == 5);
  const OwnedSeq wrong = random_walk(rng, 5, 3);
  Status s = set.checked_add(7, wrong.view(), summarize(wrong.view(), p));
  CHECK(s.IsInvalidArgument());
  CHECK(s.message().find("sequence 7") != std::string::npos);
  SeqSummary damaged = summarize(a.view(), p);
  damaged.upper.pop_back();
  CHECK(set.checked_add(8, a.view(), damaged).IsInvalidArgument());
  CHECK(set.size() == 1);
}

namespace {

// summarize()'s contract computed directly: the windowed max/min of every
// dimension, the sums in double in frame order, the radius rule.
void check_against_direct(const SequenceSet& set, size_t i, double band) {
  const SeqView v = set.view(i);
  const uint32_t radius =
      static_cast<uint32_t>(std::max(1.0, std::ceil(std::max(0.0, band) * (v.frames - 1.0))));
  CHECK(set.envelope_radius(i) == radius);
  bool envelope_equal = true;
  for (uint32_t k = 0; k < v.frames; ++k) {
    const uint32_t lo = k > radius ? k - radius : 0, hi = std::min<uint64_t>(uint64_t{k} + radius, v.frames - 1);
    for (uint32_t c = 0; c < v.dims; ++c) {
      float mx = v.frame(lo)[c], mn = mx;
      for (uint32_t j = lo; j <= hi; ++j) mx = std::max(mx, v.frame(j)[c]), mn = std::min(mn, v.frame(j)[c]);
      envelope_equal = envelope_equal && set.upper(i)[size_t{k} * v.dims + c] == mx &&
                       set.lower(i)[size_t{k} * v.dims + c] == mn;
    }
  }
  CHECK(envelope_equal);
  double norms = 0;
  std::vector<double> sums(v.dims, 0.0);
  for (uint32_t k = 0; k < v.frames; ++k) {
    double sq = 0;
    for (uint32_t c = 0; c < v.dims; ++c) sums[c] += v.frame(k)[c], sq += double{v.frame(k)[c]} * v.frame(k)[c];
    norms += std::sqrt(sq);
  }
  for (uint32_t c = 0; c < v.dims; ++c) CHECK(set.frame_sum(i)[c] == static_cast<float>(sums[c]));
  CHECK(set.norm_sum(i) == static_cast<float>(norms));
}

}  // namespace

TEST_CASE("SequenceSet summarizing in place meets summarize()'s contract, also across blocks and derived sets") {
  std::mt19937_64 rng(9);
  const uint32_t dims = 12;
  DistanceParams p;
  p.band = 0.1;
  Workspace ws;
  SequenceSet set(dims);
  // 2 000-frame sequences: 72 000 floats each with the envelope, past the
  // first block (64 Ki floats), so appends open new blocks.
  for (uint32_t frames : {30u, 2000u, 5u, 2000u, 2000u, 1u}) {
    const OwnedSeq seq = random_walk(rng, frames, dims);
    REQUIRE(set.checked_add_summarizing(frames, seq.view(), p, ws).ok());
  }
  CHECK(set.block_count() >= 2);
  SequenceSet copied(set);  // shares the blocks, appends to its own
  SequenceSet derived(dims);
  for (size_t i = 0; i < set.size(); ++i) derived.add_shared(set, i);
  for (SequenceSet* grown : {&copied, &derived}) {
    for (uint32_t frames : {700u, 3u}) {
      const OwnedSeq seq = random_walk(rng, frames, dims);
      REQUIRE(grown->checked_add_summarizing(frames, seq.view(), p, ws).ok());
    }
  }
  for (const SequenceSet* each : {&set, &copied, &derived}) {
    for (size_t i = 0; i < each->size(); ++i) check_against_direct(*each, i, p.band);
  }
  // Appending to the copies left the original's sequences where they were.
  for (size_t i = 0; i < set.size(); ++i) CHECK(copied.view(i).data == set.view(i).data);
}

TEST_CASE("SequenceSet summarizing in place equals adding summarize()'s summary, bit for bit") {
  std::mt19937_64 rng(5);
  for (uint32_t dims : {1u, 3u, 12u}) {
    for (double band : {0.0, 0.1, 0.3, 1.0}) {
      DistanceParams p;
      p.band = band;
      SequenceSet given(dims), in_place(dims);
      Workspace ws;  // one for every sequence, as a load uses it
      // Lengths around the envelope's block sizes, long ones after short
      // ones (the workspace grows) and short after long (stale buffer tails).
      for (uint32_t frames : {1u, 2u, 7u, 64u, 65u, 300u, 3u, 129u, 1u, 40u}) {
        const OwnedSeq seq = random_walk(rng, frames, dims);
        given.add(frames, seq.view(), summarize(seq.view(), p));
        REQUIRE(in_place.checked_add_summarizing(frames, seq.view(), p, ws).ok());
      }
      REQUIRE(in_place.size() == given.size());
      for (size_t i = 0; i < given.size(); ++i) {
        const size_t count = static_cast<size_t>(given.view(i).frames) * dims;
        CHECK(in_place.id(i) == given.id(i));
        CHECK(std::equal(given.view(i).data, given.view(i).data + count, in_place.view(i).data));
        CHECK(std::equal(given.upper(i), given.upper(i) + count, in_place.upper(i)));
        CHECK(std::equal(given.lower(i), given.lower(i) + count, in_place.lower(i)));
        CHECK(in_place.envelope_radius(i) == given.envelope_radius(i));
        CHECK(std::equal(given.frame_sum(i), given.frame_sum(i) + dims, in_place.frame_sum(i)));
        CHECK(in_place.norm_sum(i) == given.norm_sum(i));
        // The ERP bound on the set's sums is the bound on the summaries.
        const SeqSummary q = summarize(given.view(0), p);
        CHECK(erp_lower_bound(q, in_place.frame_sum(i), in_place.norm_sum(i)) ==
              erp_lower_bound(q, given.full_summary(i)));
      }
    }
  }
  SequenceSet set(3);
  Workspace ws;
  DistanceParams p;
  const OwnedSeq wrong_dims = random_walk(rng, 4, 2);
  Status s = set.checked_add_summarizing(9, wrong_dims.view(), p, ws);
  CHECK(s.IsInvalidArgument());
  CHECK(s.message().find("sequence 9") != std::string::npos);
  OwnedSeq bad = random_walk(rng, 4, 3);
  bad.data[5] = std::numeric_limits<float>::quiet_NaN();
  CHECK(set.checked_add_summarizing(10, bad.view(), p, ws).IsInvalidArgument());
  CHECK(set.size() == 0);
}

TEST_CASE("SequenceSet chains blocks instead of reallocating: earlier sequences never move") {
  std::mt19937_64 rng(5);
  DistanceParams p;
  SequenceSet set(kDims);
  std::vector<OwnedSeq> store;
  std::vector<const float*> where;
  while (set.block_count() < 3) {  // past two blocks' capacity
    store.push_back(random_walk(rng, 200, kDims));
    set.add(store.size(), store.back().view(), summarize(store.back().view(), p));
    where.push_back(set.view(set.size() - 1).data);
  }
  for (size_t i = 0; i < set.size(); ++i) {
    CHECK(set.view(i).data == where[i]);
    CHECK(std::equal(store[i].data.begin(), store[i].data.end(), set.view(i).data));
    const SeqSummary expect = summarize(store[i].view(), p);
    CHECK(std::equal(expect.upper.begin(), expect.upper.end(), set.upper(i)));
    CHECK(std::equal(expect.lower.begin(), expect.lower.end(), set.lower(i)));
  }
  const OwnedSeq q = random_walk(rng, 150, kDims);
  ScanOptions o;
  o.threads = 1;
  check_same(knn_scan(set, q.view(), 5, p, o, nullptr), naive_knn_scan(set, q.view(), 5, p, o, nullptr));
}

TEST_CASE("SequenceSet::add_shared derives a set that outlives its source and scans the same") {
  std::mt19937_64 rng(3);
  DistanceParams p;
  std::vector<OwnedSeq> store;
  auto base = std::make_unique<SequenceSet>(make_set(rng, 90, p, &store));
  // Derived twice, as a snapshot after removing every fifth clip and adding
  // new ones, then the same again from the derived set (blocks of both kept).
  auto derive = [&](const SequenceSet& from, size_t extra) {
    SequenceSet out(kDims);
    for (size_t i = 0; i < from.size(); ++i)
      if (i % 5 != 4) out.add_shared(from, i);
    for (size_t j = 0; j < extra; ++j) {
      store.push_back(random_walk(rng, 30, kDims));
      out.add(5000 + store.size(), store.back().view(), summarize(store.back().view(), p));
    }
    return out;
  };
  SequenceSet once = derive(*base, 7);
  SequenceSet twice = derive(once, 5);
  CHECK(once.block_count() == base->block_count() + 1);  // the base's blocks, shared, and one of its own
  CHECK(twice.block_count() == base->block_count() + 2);
  // The equivalent set built by copying, from the surviving sequences.
  SequenceSet copied(kDims);
  for (size_t i = 0; i < twice.size(); ++i) copied.add(twice.id(i), twice.view(i), twice.full_summary(i));
  base.reset();  // the derived sets hold what they share (ASan checks the reads below)
  const SequenceSet derived = std::move(twice);
  REQUIRE(derived.size() == copied.size());
  for (size_t i = 0; i < derived.size(); ++i) {
    CHECK(derived.id(i) == copied.id(i));
    REQUIRE(derived.view(i).frames == copied.view(i).frames);
    CHECK(std::equal(derived.view(i).data, derived.view(i).data + derived.view(i).frames * kDims, copied.view(i).data));
    CHECK(derived.full_summary(i).upper == copied.full_summary(i).upper);
    CHECK(derived.full_summary(i).lower == copied.full_summary(i).lower);
  }
  const OwnedSeq q = random_walk(rng, 40, kDims);
  ScanOptions so;
  for (size_t k : {size_t{1}, size_t{10}}) check_same(knn_scan(derived, q.view(), k, p, so, nullptr), knn_scan(copied, q.view(), k, p, so, nullptr));
}

TEST_CASE("SequenceSet sharing: a reused source address and a source that keeps growing") {
  std::mt19937_64 rng(5);
  DistanceParams p;
  std::vector<OwnedSeq> store;
  for (int i = 0; i < 8; ++i) store.push_back(random_walk(rng, 20 + 5 * i, kDims));
  auto fill = [&](SequenceSet& set, size_t first, size_t count) {
    for (size_t i = first; i < first + count; ++i) set.add(i, store[i].view(), summarize(store[i].view(), p));
  };
  // The same address for two different sources (std::optional's storage).
  std::optional<SequenceSet> slot;
  slot.emplace(kDims);
  fill(*slot, 0, 2);
  SequenceSet derived(kDims);
  derived.add_shared(*slot, 1);
  slot.reset();
  slot.emplace(kDims);
  fill(*slot, 4, 4);
  derived.add_shared(*slot, 3);  // store[7], not a view into the first source's block
  REQUIRE(derived.size() == 2);
  CHECK(derived.block_count() == 2);
  CHECK(derived.id(1) == 7);
  REQUIRE(derived.view(1).frames == store[7].view().frames);
  CHECK(std::equal(store[7].data.begin(), store[7].data.end(), derived.view(1).data));
  CHECK(std::equal(store[1].data.begin(), store[1].data.end(), derived.view(0).data));
  // A source that grows after sharing writes to a new block of its own: the
  // derived set's frames do not move.
  const float* before = derived.view(1).data;
  for (int round = 0; round < 40; ++round) fill(*slot, round % 8, 1);
  CHECK(derived.view(1).data == before);
  CHECK(std::equal(store[7].data.begin(), store[7].data.end(), derived.view(1).data));
  // Likewise for a copy.
  SequenceSet copy = *slot;
  const float* copied = copy.view(0).data;
  for (int round = 0; round < 40; ++round) fill(*slot, round % 8, 1);
  CHECK(copy.view(0).data == copied);
  CHECK(std::equal(store[4].data.begin(), store[4].data.end(), copy.view(0).data));
}

}  // namespace
}  // namespace mocapdb::distance
