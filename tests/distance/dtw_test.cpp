// DTW kernel, band rule and lower bounds against the full-matrix reference.
#include <doctest/doctest.h>

#include "distance/distance_test_util.h"
#include "engine/distance/band.h"
#include "engine/distance/dtw.h"
#include "engine/distance/lower_bounds.h"

namespace mocapdb::distance {
namespace {

using testing::OwnedSeq;
using testing::random_walk;

const uint32_t kLengths[] = {1, 2, 3, 5, 8, 13, 20, 37, 50, 80};
const double kBands[] = {0.0, 0.1, 0.25, 1.0};

TEST_CASE("band rule: windows match the definition, are monotone and connect the corners") {
  for (uint32_t n : kLengths) {
    for (uint32_t m : kLengths) {
      for (double b : kBands) {
        const Band band(n, m, b);
        BandRows rows(band);
        uint32_t prev_lo = 0, prev_hi = 0;
        for (uint32_t i = 0; i < n; ++i, rows.next()) {
          const uint32_t lo = band.lo(i), hi = band.hi(i);
          REQUIRE(lo <= hi);
          CHECK(rows.lo() == lo);  // the division-free iterator agrees
          CHECK(rows.hi() == hi);
          for (uint32_t j = 0; j < m; ++j) {
            CHECK((j >= lo && j <= hi) == testing::reference_in_band(i, j, n, m, b));
            CHECK(band.contains(i, j) == Band(m, n, b).contains(j, i));  // symmetric
          }
          if (i > 0) {
            CHECK(lo >= prev_lo);
            CHECK(hi >= prev_hi);
            CHECK(lo <= prev_hi + 1);  // a path can step from row i-1 into row i
          }
          prev_lo = lo;
          prev_hi = hi;
        }
        CHECK(band.lo(0) == 0);
        CHECK(band.hi(n - 1) == m - 1);
      }
    }
  }
}

TEST_CASE("band rule: equal lengths give |i-j| <= floor(band*(n-1))") {
  const Band band(51, 51, 0.1);
  for (uint32_t i = 0; i < 51; ++i) {
    CHECK(band.lo(i) == (i >= 5 ? i - 5 : 0));
    CHECK(band.hi(i) == std::min(50u, i + 5));
  }
  const Band diagonal(30, 30, 0.0);
  for (uint32_t i = 0; i < 30; ++i) CHECK((diagonal.lo(i) == i && diagonal.hi(i) == i));
}

TEST_CASE("DTW equals the full-matrix reference for many lengths and bands") {
  std::mt19937_64 rng(12345);
  Workspace ws;
  DistanceParams p;
  for (uint32_t n : kLengths) {
    for (uint32_t m : kLengths) {
      for (double b : kBands) {
        const OwnedSeq x = random_walk(rng, n, 8), y = random_walk(rng, m, 8);
        p.band = b;
        const double got = compute(x.view(), y.view(), p, kInfinity, ws);
        const double want = testing::reference_dtw(x.view(), y.view(), b);
        INFO("n=", n, " m=", m, " band=", b);
        CHECK(std::isfinite(got));
        CHECK(testing::close(got, want));
        // Both cost layouts give the same bits.
        const double rm = dtw_squared(x.view(), y.view(), b, kInfinity, nullptr, ws, CostLayout::kRowMajor);
        const double tr = dtw_squared(x.view(), y.view(), b, kInfinity, nullptr, ws, CostLayout::kTransposed);
        CHECK(rm == tr);
        // The benchmarks' scalar baseline computes the same distance over
        // the same cells.
        std::vector<double> matrix;
        uint64_t cells = 0;
        CHECK(testing::close(dtw_reference_full_matrix(x.view(), y.view(), b, matrix, &cells), want));
        uint64_t in_band = 0;
        for (uint32_t i = 0; i < n; ++i)
          for (uint32_t j = 0; j < m; ++j) in_band += testing::reference_in_band(i, j, n, m, b);
        CHECK(cells == in_band);
      }
    }
  }
}

TEST_CASE("DTW with band 0 on equal lengths is the Euclidean distance; band 1 is unconstrained") {
  std::mt19937_64 rng(7);
  Workspace ws;
  const OwnedSeq x = random_walk(rng, 40, 6), y = random_walk(rng, 40, 6);
  DistanceParams p;
  p.band = 0.0;
  double euclid = 0;
  for (uint32_t t = 0; t < 40; ++t) euclid += testing::frame_sq(x.view(), t, y.view(), t);
  CHECK(testing::close(compute(x.view(), y.view(), p, kInfinity, ws), std::sqrt(euclid)));
  p.band = 1.0;
  const double full = compute(x.view(), y.view(), p, kInfinity, ws);
  p.band = 5.0;
  CHECK(compute(x.view(), y.view(), p, kInfinity, ws) == full);
  CHECK(testing::close(full, testing::reference_dtw(x.view(), y.view(), 100.0)));
}

TEST_CASE("abandoning returns +inf or the exact value, never anything else") {
  std::mt19937_64 rng(99);
  std::uniform_int_distribution<uint32_t> len(2, 70);
  std::uniform_real_distribution<double> frac(0.0, 1.6);
  Workspace ws;
  DistanceParams p;
  int abandoned = 0, kept = 0;
  for (int trial = 0; trial < 400; ++trial) {
    const OwnedSeq x = random_walk(rng, len(rng), 8), y = random_walk(rng, len(rng), 8);
    p.band = kBands[trial % 4];
    const double exact = compute(x.view(), y.view(), p, kInfinity, ws);
    const double threshold = exact * frac(rng);
    const double got = compute(x.view(), y.view(), p, threshold, ws);
    if (got == kInfinity) {
      ++abandoned;
      CHECK(exact > threshold);
    } else {
      ++kept;
      CHECK(got == exact);
    }
    CHECK(compute(x.view(), y.view(), p, exact, ws) == exact);  // a tie is never abandoned
  }
  CHECK(abandoned > 50);
  CHECK(kept > 50);
}

TEST_CASE("bounds and the DP round alike: on 1-4 frames LB_Kim is the DTW itself, never above it") {
  // The frame costs of the bounds and of the DP must round the same way
  // (no FMA contraction in either: CMakeLists.txt), or a bound equal to the
  // distance by construction exceeds it by an ulp under -march=native.
  std::mt19937_64 rng(99);
  std::uniform_int_distribution<uint32_t> len(1, 4);
  Workspace ws;
  for (int trial = 0; trial < 4000; ++trial) {
    const uint32_t dims = trial % 2 ? 8 : 2;
    const OwnedSeq x = random_walk(rng, len(rng), dims), y = random_walk(rng, len(rng), dims);
    DistanceParams p;
    p.band = kBands[trial % 4];
    const double exact_sq = dtw_squared(x.view(), y.view(), p.band, kInfinity, nullptr, ws);
    INFO("n=", x.frames, " m=", y.frames, " d=", dims);
    CHECK(lb_kim_sq(x.view(), y.view()) <= exact_sq);
    CHECK(lower_bound(x.view(), y.view(), summarize(y.view(), p), p, kInfinity) <= std::sqrt(exact_sq));
  }
}

TEST_CASE("lower bounds never exceed the distance, for any pair of lengths") {
  std::mt19937_64 rng(4242);
  std::uniform_int_distribution<uint32_t> len(1, 90);
  Workspace ws;
  DistanceParams p;
  double keogh_total = 0, improved_total = 0, dtw_total = 0;
  for (int trial = 0; trial < 600; ++trial) {
    const OwnedSeq x = random_walk(rng, len(rng), 8), y = random_walk(rng, len(rng), 8);
    p.band = kBands[trial % 4];
    // Summaries built with another band are still valid (only looser).
    DistanceParams summary_params = p;
    summary_params.band = kBands[(trial / 4) % 4];
    const SeqSummary ys = summarize(y.view(), summary_params);
    const double exact_sq = dtw_squared(x.view(), y.view(), p.band, kInfinity, nullptr, ws);
    const double lb = lower_bound(x.view(), y.view(), ys, p, kInfinity);
    const double kim = lb_kim_sq(x.view(), y.view());
    const double keogh = lb_keogh_sq(x.view(), y.frames, ys.upper.data(), ys.lower.data(),
                                     ys.envelope_radius, p.band, nullptr);
    const double improved = lb_improved_sq(x.view(), y.view(), ys, p.band, nullptr, ws);
    std::vector<int32_t> cover(x.frames);
    covering_frames(x.frames, y.frames, ys.envelope_radius, p.band, cover.data());
    CHECK(lb_keogh_cover_sq(x.view(), cover.data(), ys.upper.data(), ys.lower.data(), nullptr) == keogh);
    INFO("n=", x.frames, " m=", y.frames, " band=", p.band);
    CHECK(lb <= std::sqrt(exact_sq));
    CHECK(kim <= exact_sq);
    CHECK(keogh <= exact_sq);
    CHECK(improved <= exact_sq);
    CHECK(improved >= keogh * (1 - 1e-4));
    keogh_total += keogh;
    improved_total += improved;
    dtw_total += exact_sq;
  }
  // The bounds are not vacuous.
  CHECK(keogh_total > 0.2 * dtw_total);
  CHECK(improved_total > keogh_total);
}

TEST_CASE("LB_Kim from the endpoint table equals LB_Kim on the sequences, for every length") {
  std::mt19937_64 rng(77);
  std::uniform_int_distribution<uint32_t> len(1, 12);
  for (uint32_t dims : {3u, 12u}) {
    std::vector<OwnedSeq> seqs;
    EndpointTable table(dims);
    for (int i = 0; i < 60; ++i) {
      seqs.push_back(random_walk(rng, i < 8 ? static_cast<uint32_t>(i % 6 + 1) : len(rng), dims));
      table.append(seqs.back().view());
      if (i == 5) table.append_missing();
    }
    REQUIRE(table.size() == seqs.size() + 1);
    for (int t = 0; t < 40; ++t) {
      const OwnedSeq q = random_walk(rng, t < 6 ? static_cast<uint32_t>(t + 1) : len(rng), dims);
      for (size_t i = 0, entry = 0; i < seqs.size(); ++i, ++entry) {
        if (entry == 6) ++entry;  // the missing one
        CAPTURE(i);
        CHECK(lb_kim_sq(q.view(), table, entry) == lb_kim_sq(q.view(), seqs[i].view()));
      }
      CHECK(lb_kim_sq(q.view(), table, 6) == kInfinity);
    }
  }
}

TEST_CASE("LB_Kim and the ERP sums bound of a block of the endpoint table equal the per-entry ones, bit for bit") {
  std::mt19937_64 rng(78);
  std::uniform_int_distribution<uint32_t> len(1, 14);
  std::uniform_real_distribution<float> sum(-40.0f, 40.0f);
  for (uint32_t dims : {3u, 12u, 16u}) {
    for (size_t entries : {1u, 7u, 8u, 9u, 61u}) {
      CAPTURE(dims);
      CAPTURE(entries);
      std::vector<OwnedSeq> seqs;
      std::vector<std::vector<float>> sums;
      std::vector<float> norms;
      EndpointTable table(dims, /*with_sums=*/true);
      for (size_t i = 0; i < entries; ++i) {
        if (i % 13 == 4) {  // a missing entry now and then
          table.append_missing();
          seqs.emplace_back();
          sums.emplace_back();
          norms.push_back(0.0f);
          continue;
        }
        seqs.push_back(random_walk(rng, i < 6 ? static_cast<uint32_t>(i + 1) : len(rng), dims));
        sums.emplace_back(dims);
        for (float& v : sums.back()) v = sum(rng);
        norms.push_back(std::fabs(sum(rng)));
        table.append(seqs.back().view(), sums.back().data(), norms.back());
      }
      REQUIRE(table.size() == entries);
      REQUIRE(table.blocks() == (entries + 7) / 8);
      for (int t = 0; t < 12; ++t) {
        const OwnedSeq q = random_walk(rng, t < 5 ? static_cast<uint32_t>(t + 1) : len(rng), dims);
        std::vector<float> q_sum(dims);
        for (float& v : q_sum) v = sum(rng);
        const float q_norm = std::fabs(sum(rng));
        SeqSummary qs;
        qs.frame_sum = q_sum;
        qs.norm_sum = q_norm;
        for (size_t b = 0; b < table.blocks(); ++b) {
          double kim[EndpointTable::kLanes], erp[EndpointTable::kLanes];
          lb_kim_block_sq(q.view(), table, b, kim);
          erp_sums_bound_block(q_sum.data(), q_norm, table, b, erp);
          for (size_t l = 0; l < EndpointTable::kLanes; ++l) {
            const size_t entry = b * EndpointTable::kLanes + l;
            CAPTURE(entry);
            if (entry >= entries) {
              CHECK(kim[l] == kInfinity);
              continue;
            }
            CHECK(kim[l] == lb_kim_sq(q.view(), table, entry));
            if (seqs[entry].frames == 0) {
              CHECK(kim[l] == kInfinity);
              continue;
            }
            CHECK(kim[l] == lb_kim_sq(q.view(), seqs[entry].view()));
            CHECK(erp[l] == erp_lower_bound(qs, sums[entry].data(), norms[entry]));
          }
        }
      }
    }
  }
}

TEST_CASE("LB_Keogh per-row terms are a valid suffix bound for abandoning") {
  std::mt19937_64 rng(5);
  Workspace ws;
  for (int trial = 0; trial < 200; ++trial) {
    const OwnedSeq x = random_walk(rng, 20 + trial % 50, 8), y = random_walk(rng, 30 + trial % 40, 8);
    const double band = 0.1;
    DistanceParams p;
    p.band = band;
    const SeqSummary ys = summarize(y.view(), p);
    std::vector<double> rows(x.frames + 1, 0.0);
    lb_keogh_sq(x.view(), y.frames, ys.upper.data(), ys.lower.data(), ys.envelope_radius, band, rows.data());
    rows[x.frames] = 0;
    for (uint32_t r = x.frames; r-- > 0;) rows[r] += rows[r + 1];
    const double exact = dtw_squared(x.view(), y.view(), band, kInfinity, nullptr, ws);
    const double threshold = exact * (trial % 2 ? 0.9 : 1.0 + 1e-6);
    const double got = dtw_squared(x.view(), y.view(), band, threshold, rows.data(), ws);
    if (got != kInfinity) {
      CHECK(got == exact);
    } else {
      CHECK(exact > threshold);
    }
  }
}

TEST_CASE("envelope is the windowed max/min") {
  // Lengths around the block size 2 * radius + 1 (one, two and many blocks,
  // a last block cut short), compiled-in and other widths, one workspace
  // reused from long to short sequences.
  std::mt19937_64 rng(3);
  Workspace ws;
  for (uint32_t dims : {3u, 12u, 1u}) {
    for (uint32_t frames : {1u, 2u, 3u, 7u, 11u, 12u, 33u, 200u, 5u}) {
      const OwnedSeq x = random_walk(rng, frames, dims);
      for (uint32_t radius : {0u, 1u, 2u, 5u, 6u, 40u, 1u << 20}) {
        std::vector<float> up(frames * dims, -7.0f), lo(frames * dims, 7.0f);
        envelope(x.view(), radius, up.data(), lo.data(), ws);
        for (uint32_t t = 0; t < frames; ++t) {
          for (uint32_t k = 0; k < dims; ++k) {
            float mx = -1e30f, mn = 1e30f;
            const uint32_t last = static_cast<uint32_t>(std::min<uint64_t>(frames - 1, uint64_t{t} + radius));
            for (uint32_t j = (t > radius ? t - radius : 0); j <= last; ++j) {
              mx = std::max(mx, x.view().frame(j)[k]);
              mn = std::min(mn, x.view().frame(j)[k]);
            }
            INFO("dims " << dims << " frames " << frames << " radius " << radius << " t " << t << " k " << k);
            CHECK(up[t * dims + k] == mx);
            CHECK(lo[t * dims + k] == mn);
          }
        }
      }
    }
  }
}

TEST_CASE("DTW is symmetric up to rounding and zero on identical sequences") {
  std::mt19937_64 rng(8);
  Workspace ws;
  DistanceParams p;
  for (int trial = 0; trial < 50; ++trial) {
    const OwnedSeq x = random_walk(rng, 10 + trial, 8), y = random_walk(rng, 60 - trial, 8);
    CHECK(testing::close(compute(x.view(), y.view(), p, kInfinity, ws),
                         compute(y.view(), x.view(), p, kInfinity, ws), 1e-9));
    CHECK(compute(x.view(), x.view(), p, kInfinity, ws) == 0.0);
  }
}

}  // namespace
}  // namespace mocapdb::distance
