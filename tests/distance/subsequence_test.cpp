// Subsequence DTW (engine/distance/subsequence.h): the kernel against the
// full-matrix reference and against every path enumerated by brute force;
// planted motions found where they were planted (also played at half and
// double speed); the scans equal their naive form for every k, thread
// count, mask and matches per sequence.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <functional>
#include <thread>
#include <random>
#include <vector>

#include "distance/distance_test_util.h"
#include "engine/distance/subsequence.h"

namespace mocapdb::distance {
namespace {

using testing::OwnedSeq;
using testing::random_walk;

double cost(SeqView a, uint32_t i, SeqView b, uint32_t j) { return testing::frame_sq(a, i, b, j); }

// Every path of the step set, walked forward from every start: the best
// (path sum, end) over all of them, and that path's begin.
struct Brute {
  double best = kInfinity;
  uint32_t begin = 0, end = 0;
};
void walk(SeqView q, SeqView s, uint32_t i, uint32_t j, double sum, uint32_t begin, Brute& out) {
  if (i + 1 == q.frames) {
    if (sum < out.best || (sum == out.best && j + 1 < out.end)) out = {sum, begin, j + 1};
    return;
  }
  if (j + 1 < s.frames) walk(q, s, i + 1, j + 1, sum + cost(q, i + 1, s, j + 1), begin, out);
  if (j + 2 < s.frames) walk(q, s, i + 1, j + 2, sum + cost(q, i + 1, s, j + 2), begin, out);
  if (i + 2 < q.frames && j + 1 < s.frames)
    walk(q, s, i + 2, j + 1, sum + cost(q, i + 1, s, j + 1) + cost(q, i + 2, s, j + 1), begin, out);
}
Brute brute_force(SeqView q, SeqView s) {
  Brute out;
  for (uint32_t b = 0; b < s.frames; ++b) {
    walk(q, s, 0, b, cost(q, 0, s, b), b, out);
    // The (2,1) step from row -1: query frames 0 and 1 both on stored frame b.
    if (q.frames >= 2) walk(q, s, 1, b, cost(q, 0, s, b) + cost(q, 1, s, b), b, out);
  }
  return out;
}

OwnedSeq slice(const OwnedSeq& s, uint32_t begin, uint32_t end, uint32_t step = 1, uint32_t repeat = 1) {
  OwnedSeq out{{}, 0, s.dims};
  for (uint32_t t = begin; t < end; t += step)
    for (uint32_t r = 0; r < repeat; ++r) {
      out.data.insert(out.data.end(), s.data.begin() + static_cast<long>(t) * s.dims,
                      s.data.begin() + static_cast<long>(t + 1) * s.dims);
      ++out.frames;
    }
  return out;
}

OwnedSeq concat(const std::vector<const OwnedSeq*>& parts) {
  OwnedSeq out{{}, 0, parts.front()->dims};
  for (const OwnedSeq* p : parts) {
    out.data.insert(out.data.end(), p->data.begin(), p->data.end());
    out.frames += p->frames;
  }
  return out;
}

TEST_CASE("subsequence DTW equals every path enumerated by brute force, and the full-matrix reference") {
  std::mt19937_64 rng(11);
  SubsequenceWorkspace ws;
  std::vector<SubsequenceMatch> out;
  int compared = 0;
  for (uint32_t n = 1; n <= 6; ++n)
    for (uint32_t m = 1; m <= 9; ++m)
      for (uint32_t dims : {1u, 3u}) {
        const OwnedSeq q = random_walk(rng, n, dims), s = random_walk(rng, m, dims);
        const Brute brute = brute_force(q.view(), s.view());
        const SubsequenceMatch ref = subsequence_reference(q.view(), s.view());
        const bool found = subsequence_matches(q.view(), s.view(), kInfinity, 1, true, ws, out);
        CAPTURE(n);
        CAPTURE(m);
        if (!(brute.best < kInfinity)) {  // the stored sequence is shorter than half the query
          CHECK(2 * m < n);
          CHECK(!(ref.distance < kInfinity));
          CHECK(out.empty());
          continue;
        }
        REQUIRE(found);
        REQUIRE(out.size() == 1);
        // The brute force sums double costs, the kernels float ones.
        CHECK(ref.distance == doctest::Approx(std::sqrt(brute.best)).epsilon(1e-6));
        CHECK(out[0].distance == doctest::Approx(std::sqrt(brute.best)).epsilon(1e-6));
        CHECK(ref.begin == brute.begin);
        CHECK(ref.end == brute.end);
        CHECK(out[0].begin == brute.begin);
        CHECK(out[0].end == brute.end);
        ++compared;
      }
  CHECK(compared > 80);
}

TEST_CASE("subsequence DTW kernel equals the reference on longer random pairs, with and without abandoning") {
  std::mt19937_64 rng(12);
  std::uniform_int_distribution<uint32_t> len(1, 60);
  SubsequenceWorkspace ws;
  std::vector<SubsequenceMatch> out;
  for (int trial = 0; trial < 300; ++trial) {
    const uint32_t dims = 1 + static_cast<uint32_t>(trial % 12);
    const OwnedSeq q = random_walk(rng, len(rng), dims), s = random_walk(rng, 3 * len(rng), dims);
    const SubsequenceMatch ref = subsequence_reference(q.view(), s.view());
    subsequence_matches(q.view(), s.view(), kInfinity, 1, true, ws, out);
    if (!(ref.distance < kInfinity)) {
      CHECK(out.empty());
      continue;
    }
    REQUIRE(out.size() == 1);
    CHECK(out[0].distance == doctest::Approx(ref.distance).epsilon(1e-12));
    CHECK(out[0].begin == ref.begin);
    CHECK(out[0].end == ref.end);
    // Abandoning: at the distance itself the match is kept; below it the DP
    // stops (or finds nothing) and reports no match.
    CHECK(subsequence_matches(q.view(), s.view(), ref.distance, 1, true, ws, out));
    REQUIRE(out.size() == 1);
    CHECK(out[0].begin == ref.begin);
    CHECK_FALSE(subsequence_matches(q.view(), s.view(), ref.distance * 0.999 - 1e-6, 1, true, ws, out));
    CHECK(out.empty());
  }
}

TEST_CASE("subsequence DTW kernel breaks ties as the reference does (small-integer frames: many equal sums)") {
  std::mt19937_64 rng(17);
  std::uniform_int_distribution<int> value(0, 2);
  std::uniform_int_distribution<uint32_t> len(1, 12);
  SubsequenceWorkspace ws;
  std::vector<SubsequenceMatch> out;
  int ties_met = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    OwnedSeq q{{}, len(rng), 1}, s{{}, 0, 1};
    s.frames = q.frames / 2 + len(rng);  // at least half the query: a match exists
    for (uint32_t t = 0; t < q.frames; ++t) q.data.push_back(static_cast<float>(value(rng)));
    for (uint32_t t = 0; t < s.frames; ++t) s.data.push_back(static_cast<float>(value(rng)));
    const SubsequenceMatch ref = subsequence_reference(q.view(), s.view());
    REQUIRE(subsequence_matches(q.view(), s.view(), kInfinity, 1, true, ws, out));
    CHECK(out[0] == ref);
    ties_met += ref.distance == 0.0;
  }
  CHECK(ties_met > 100);  // many queries match several places exactly
}

TEST_CASE("subsequence DTW finds a planted motion, also at half and at double speed") {
  std::mt19937_64 rng(13);
  const OwnedSeq s = random_walk(rng, 200, 6);
  SubsequenceWorkspace ws;
  std::vector<SubsequenceMatch> out;
  SUBCASE("as stored") {
    const OwnedSeq q = slice(s, 60, 100);
    REQUIRE(subsequence_matches(q.view(), s.view(), kInfinity, 1, true, ws, out));
    CHECK(out[0] == SubsequenceMatch{60, 100, 0.0});
  }
  SUBCASE("the query plays it twice as fast (every other frame): (1,2) steps") {
    const OwnedSeq q = slice(s, 60, 120, 2);
    REQUIRE(q.frames == 30);
    REQUIRE(subsequence_matches(q.view(), s.view(), kInfinity, 1, true, ws, out));
    CHECK(out[0] == SubsequenceMatch{60, 119, 0.0});
  }
  SUBCASE("the query plays it half as fast (every frame twice): (2,1) steps") {
    const OwnedSeq q = slice(s, 60, 90, 1, 2);
    REQUIRE(subsequence_matches(q.view(), s.view(), kInfinity, 1, true, ws, out));
    CHECK(out[0] == SubsequenceMatch{60, 90, 0.0});
  }
  SUBCASE("three times as slow is beyond the slope limit: no exact match") {
    const OwnedSeq q = slice(s, 60, 90, 1, 3);
    REQUIRE(subsequence_matches(q.view(), s.view(), kInfinity, 1, true, ws, out));
    CHECK(out[0].distance > 0.01);
  }
}

TEST_CASE("subsequence DTW: several matches per sequence do not overlap and come best first") {
  std::mt19937_64 rng(14);
  const OwnedSeq a = random_walk(rng, 80, 4), gap = random_walk(rng, 50, 4), motion = random_walk(rng, 30, 4);
  const OwnedSeq noisy = testing::warp(rng, motion, 0.05);
  const OwnedSeq s = concat({&a, &motion, &gap, &noisy, &gap});
  SubsequenceWorkspace ws;
  std::vector<SubsequenceMatch> out;
  REQUIRE(subsequence_matches(motion.view(), s.view(), kInfinity, 3, true, ws, out));
  REQUIRE(out.size() == 3);
  CHECK(out[0] == SubsequenceMatch{80, 110, 0.0});
  const uint32_t noisy_at = 80 + 30 + 50;
  CHECK(out[1].begin >= noisy_at - 2);
  CHECK(out[1].end <= noisy_at + noisy.frames + 2);
  CHECK(out[1].distance > 0);
  CHECK(out[2].distance >= out[1].distance);
  for (size_t x = 0; x < out.size(); ++x)
    for (size_t y = x + 1; y < out.size(); ++y) CHECK((out[x].end <= out[y].begin || out[y].end <= out[x].begin));
  // One match asked for: the best of them.
  REQUIRE(subsequence_matches(motion.view(), s.view(), kInfinity, 1, true, ws, out));
  CHECK(out == std::vector<SubsequenceMatch>{{80, 110, 0.0}});
}

TEST_CASE("subsequence scans equal their naive form for every k, thread count, mask and matches per sequence") {
  std::mt19937_64 rng(15);
  std::uniform_int_distribution<uint32_t> len(10, 150);
  constexpr uint32_t kDims = 6;
  SequenceSet set(kDims);
  std::vector<OwnedSeq> keep;
  const DistanceParams params;
  for (uint64_t id = 0; id < 160; ++id) {
    keep.push_back(random_walk(rng, len(rng), kDims));
    if (id % 23 == 22) keep.back() = keep[keep.size() - 2];  // ties
    set.add(id, keep.back().view(), summarize(keep.back().view(), params));
  }
  std::vector<uint8_t> mask(set.size());
  for (size_t i = 0; i < mask.size(); ++i) mask[i] = i % 3 != 1;
  // Eligible sequences shorter than half the query (no path fits).
  const auto too_short = [&](const OwnedSeq& q, const ScanOptions& o) {
    uint64_t n = 0;
    for (size_t i = 0; i < set.size(); ++i)
      n += (o.mask == nullptr || (*o.mask)[i]) && set.id(i) != o.exclude_id && 2 * keep[i].frames < q.frames;
    return n;
  };
  // Workers as the database leases them: a parallel_for hook over threads
  // it did not start for this scan.
  const auto hook = [](size_t tasks, const std::function<void(size_t)>& fn) {
    std::vector<std::thread> pool;
    for (size_t t = 1; t < tasks; ++t) pool.emplace_back(fn, t);
    fn(0);
    for (auto& t : pool) t.join();
  };
  uint64_t pruned_by_box = 0, abandoned = 0;
  for (int trial = 0; trial < 6; ++trial) {
    // Queries cut from stored sequences (exact matches exist) and new walks.
    const OwnedSeq& from = keep[static_cast<size_t>(trial) * 17 % keep.size()];
    const OwnedSeq q = trial % 2 == 0 ? slice(from, 0, std::min<uint32_t>(from.frames, 25))
                                      : random_walk(rng, 5 + static_cast<uint32_t>(trial) * 12, kDims);
    for (uint32_t per : {1u, 3u})
      for (int threads : {1, 3, -3})
        for (bool masked : {false, true}) {
          ScanOptions o;
          o.threads = std::abs(threads);
          if (threads < 0) o.parallel_for = hook;
          if (masked) o.mask = &mask;
          o.exclude_id = masked ? 5 : UINT64_MAX;
          SubsequenceOptions fast, naive;
          fast.matches_per_sequence = naive.matches_per_sequence = per;
          naive.naive = true;
          ScanStats fs, ns;
          for (size_t k : {size_t{1}, size_t{7}, size_t{40}}) {
            const auto got = subsequence_knn_scan(set, q.view(), k, fast, o, &fs);
            const auto want = subsequence_knn_scan(set, q.view(), k, naive, o, &ns);
            CAPTURE(trial);
            CAPTURE(k);
            CHECK(got == want);
            CHECK(fs.candidates == ns.candidates);
            // The naive scan skips only sequences shorter than half the query.
            CHECK(ns.distances_abandoned == 0);
            CHECK(ns.pruned_by_lower_bound + ns.distances_computed == ns.candidates);
            CHECK(ns.pruned_by_lower_bound == too_short(q, o));
            pruned_by_box += fs.pruned_by_lower_bound - too_short(q, o);
            abandoned += fs.distances_abandoned;
            CHECK(fs.pruned_by_lower_bound + fs.distances_computed == fs.candidates);
            if (!got.empty()) {
              const double eps = got.back().match.distance;
              const auto r = subsequence_range_scan(set, q.view(), eps, fast, o, nullptr);
              const auto rn = subsequence_range_scan(set, q.view(), eps, naive, o, nullptr);
              CHECK(r == rn);
              CHECK(r.size() >= got.size());
            }
          }
          for (const SubsequenceHit& h : subsequence_knn_scan(set, q.view(), 40, fast, o, nullptr)) {
            if (masked) {
              CHECK(h.id != 5);
              CHECK(mask[h.id] == 1);  // ids are positions here
            }
          }
        }
  }
  // The bounds did work (answers equal to the naive scan's would also come
  // from a scan that pruned nothing).
  CHECK(pruned_by_box > 100);
  CHECK(abandoned > 100);
  MESSAGE("skipped by the box " << pruned_by_box << ", abandoned " << abandoned);
  // A query cut from a stored sequence finds it at distance 0 where it was cut.
  const OwnedSeq q = slice(keep[40], 3, std::min<uint32_t>(keep[40].frames, 13));
  const auto hits = subsequence_knn_scan(set, q.view(), 1, SubsequenceOptions{}, ScanOptions{}, nullptr);
  REQUIRE(hits.size() == 1);
  CHECK(hits[0].match.distance == 0.0);
  CHECK(hits[0].match.begin == 3);
}

TEST_CASE("subsequence scans on long takes: the chunk bound's windows give the naive answers with far fewer cells") {
  // Takes many times longer than the queries (the chunk bound applies from
  // 4 stored frames per query frame), with cut and replanted stretches so
  // that several takes hold close matches, some across chunk boundaries.
  std::mt19937_64 rng(17);
  constexpr uint32_t kDims = 5;
  SequenceSet set(kDims);
  std::vector<OwnedSeq> keep;
  const DistanceParams params;
  std::uniform_int_distribution<uint32_t> len(300, 1400);
  for (uint64_t id = 0; id < 24; ++id) {
    keep.push_back(random_walk(rng, len(rng), kDims));
    if (id >= 2 && id % 3 == 0) {  // a stretch of an earlier take, planted at an odd offset
      const OwnedSeq& from = keep[id - 2];
      const OwnedSeq head = slice(keep.back(), 0, 101 + static_cast<uint32_t>(id));
      const OwnedSeq part = slice(from, 40, 140, id % 2 ? 1 : 2);  // also at double speed
      const OwnedSeq tail = slice(keep.back(), 101 + static_cast<uint32_t>(id), keep.back().frames);
      keep.back() = concat({&head, &part, &tail});
    }
    set.add(id, keep.back().view(), summarize(keep.back().view(), params));
  }
  uint64_t naive_cells = 0, cells = 0;
  for (int trial = 0; trial < 8; ++trial) {
    const OwnedSeq& from = keep[static_cast<size_t>(trial) * 5 % keep.size()];
    const uint32_t n = 8 + static_cast<uint32_t>(trial) * 9;
    const OwnedSeq q = trial % 3 == 2 ? random_walk(rng, n, kDims) : slice(from, 50, 50 + n);
    for (uint32_t per : {1u, 3u})
      for (int threads : {1, 2}) {
        ScanOptions o;
        o.threads = threads;
        SubsequenceOptions fast, naive;
        fast.matches_per_sequence = naive.matches_per_sequence = per;
        naive.naive = true;
        for (size_t k : {size_t{1}, size_t{5}, size_t{20}}) {
          CAPTURE(trial);
          CAPTURE(per);
          CAPTURE(k);
          ScanStats fs, ns;
          const auto got = subsequence_knn_scan(set, q.view(), k, fast, o, &fs);
          const auto want = subsequence_knn_scan(set, q.view(), k, naive, o, &ns);
          CHECK(got == want);
          if (k == 1 && trial % 3 != 2) {  // a cut query: its match at distance 0 bounds the rest
            naive_cells += ns.cells;
            cells += fs.cells;
          }
          if (!want.empty()) {
            const double eps = want.back().match.distance;
            CHECK(subsequence_range_scan(set, q.view(), eps, fast, o, nullptr) ==
                  subsequence_range_scan(set, q.view(), eps, naive, o, nullptr));
          }
        }
      }
  }
  // A finite radius whose square overflows bounds nothing (and must not
  // reach the chunk bound with an infinite threshold): every match.
  const OwnedSeq q = slice(keep[3], 10, 30);
  SubsequenceOptions fast, naive;
  naive.naive = true;
  const auto all = subsequence_range_scan(set, q.view(), 1e200, fast, ScanOptions{}, nullptr);
  CHECK(all == subsequence_range_scan(set, q.view(), 1e200, naive, ScanOptions{}, nullptr));
  CHECK(all.size() == set.size());
  MESSAGE("DP cells of the cut queries' 1-NN: naive " << naive_cells << ", with the chunk bound " << cells);
  CHECK(cells * 5 < naive_cells);  // 6.1x here; 2.3x by the box bound and row abandoning alone
}

TEST_CASE("subsequence scans on long takes of small-integer frames: ties, 1-3 frame queries, takes at the 4x edge") {
  // Many equal sums (the windows' choices must break ties as the whole
  // take's DP does), the shortest queries, and takes exactly at and around
  // 4 x the query and 32 frames, chunk counts not a multiple of 4.
  std::mt19937_64 rng(18);
  std::uniform_int_distribution<int> value(0, 2);
  constexpr uint32_t kDims = 2;
  const auto integers = [&](uint32_t frames) {
    OwnedSeq out{std::vector<float>(static_cast<size_t>(frames) * kDims), frames, kDims};
    for (float& v : out.data) v = static_cast<float>(value(rng));
    return out;
  };
  for (uint32_t n : {1u, 2u, 3u, 8u, 9u}) {
    SequenceSet set(kDims);
    std::vector<OwnedSeq> keep;
    for (uint32_t frames : {4 * n, 4 * n + 1, 4 * n - 1, 32u, 33u, 31u, 40u, 97u, 203u, 350u}) {
      keep.push_back(integers(frames));
      set.add(keep.size() - 1, keep.back().view(), summarize(keep.back().view(), DistanceParams{}));
    }
    for (int trial = 0; trial < 12; ++trial) {
      const OwnedSeq q = trial % 2 ? integers(n) : slice(keep.back(), 7 * static_cast<uint32_t>(trial), 7 * static_cast<uint32_t>(trial) + n);
      for (uint32_t per : {1u, 2u, 6u})
        for (size_t k : {size_t{1}, size_t{3}, size_t{25}}) {
          CAPTURE(n);
          CAPTURE(trial);
          CAPTURE(per);
          CAPTURE(k);
          SubsequenceOptions fast, naive;
          fast.matches_per_sequence = naive.matches_per_sequence = per;
          naive.naive = true;
          const auto want = subsequence_knn_scan(set, q.view(), k, naive, ScanOptions{}, nullptr);
          CHECK(subsequence_knn_scan(set, q.view(), k, fast, ScanOptions{}, nullptr) == want);
          if (!want.empty()) {
            const double eps = want.back().match.distance;
            CHECK(subsequence_range_scan(set, q.view(), eps, fast, ScanOptions{}, nullptr) ==
                  subsequence_range_scan(set, q.view(), eps, naive, ScanOptions{}, nullptr));
          }
        }
    }
  }
}

TEST_CASE("subsequence scans: no answer for k 0, a wrong query shape, a negative range or zero matches per sequence") {
  std::mt19937_64 rng(16);
  SequenceSet set(4);
  const OwnedSeq s = random_walk(rng, 30, 4);
  set.add(0, s.view(), summarize(s.view(), DistanceParams{}));
  const OwnedSeq q = random_walk(rng, 10, 4), wrong = random_walk(rng, 10, 3);
  ScanStats st;
  st.candidates = 99;
  CHECK(subsequence_knn_scan(set, q.view(), 0, {}, {}, &st).empty());
  CHECK(st.candidates == 0);
  CHECK(subsequence_knn_scan(set, wrong.view(), 3, {}, {}, nullptr).empty());
  CHECK(subsequence_range_scan(set, q.view(), -1, {}, {}, nullptr).empty());
  CHECK(subsequence_range_scan(set, q.view(), std::nan(""), {}, {}, nullptr).empty());
  SubsequenceOptions none;
  none.matches_per_sequence = 0;
  CHECK(subsequence_knn_scan(set, q.view(), 3, none, {}, nullptr).empty());
  CHECK(subsequence_knn_scan(set, q.view(), 3, {}, {}, nullptr).size() == 1);
}

}  // namespace
}  // namespace mocapdb::distance
