#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <string>

#include "engine/embed/knn.h"

using mocapdb::embed::KnnExclusion;
using mocapdb::embed::KnnScratch;
using mocapdb::embed::KnnSearcher;

namespace {

// Reference: exact double distances to every allowed row, sorted by (d, index).
std::vector<std::pair<double, uint32_t>> brute_force(const std::vector<float>& base, size_t n, size_t dims,
                                                     const float* q, size_t k, long skip = -1,
                                                     const uint32_t* groups = nullptr, uint32_t group = 0) {
  std::vector<std::pair<double, uint32_t>> all;
  for (size_t j = 0; j < n; ++j) {
    if (static_cast<long>(j) == skip || (groups && groups[j] == group)) continue;
    double s = 0;
    for (size_t c = 0; c < dims; ++c) {
      double d = static_cast<double>(q[c]) - base[j * dims + c];
      s += d * d;
    }
    all.emplace_back(std::sqrt(s), static_cast<uint32_t>(j));
  }
  std::sort(all.begin(), all.end());
  all.resize(std::min(k, all.size()));
  return all;
}

void check_against_brute_force(const std::vector<float>& base, size_t n, size_t dims,
                               const std::vector<float>& queries, size_t m, size_t k, size_t* exact_scans,
                               bool simd) {
  KnnSearcher searcher(base.data(), n, dims, simd);
  KnnScratch scratch;
  std::vector<uint32_t> idx(m * k);
  std::vector<double> dist(m * k);
  searcher.search(queries.data(), m, k, {}, idx.data(), dist.data(), scratch);
  for (size_t r = 0; r < m; ++r) {
    auto want = brute_force(base, n, dims, queries.data() + r * dims, k);
    for (size_t p = 0; p < k; ++p) {
      REQUIRE(idx[r * k + p] == want[p].second);
      CHECK(dist[r * k + p] == doctest::Approx(want[p].first).epsilon(1e-12));
    }
  }
  *exact_scans = scratch.exact_scans;
}

}  // namespace

TEST_CASE("kNN equals brute force on continuous data, across query and base blocks") {
  const size_t n = 2500, dims = 37, m = 150, k = 12;
  std::mt19937 rng(5);
  std::normal_distribution<float> normal;
  std::vector<float> base(n * dims), queries(m * dims);
  for (float& v : base) v = 3.0f + normal(rng);
  for (float& v : queries) v = 3.0f + normal(rng);
  for (bool simd : {false, true}) {
    size_t scans = 0;
    check_against_brute_force(base, n, dims, queries, m, k, &scans, simd);
    CHECK(scans == 0);  // the float screen settles well-separated data by itself
  }
}

TEST_CASE("kNN breaks ties by index and stays exact on integer grids and duplicates") {
  // Points on a tiny integer grid: many exactly equal distances, duplicate rows.
  const size_t n = 1500, dims = 4, m = 100, k = 20;
  std::mt19937 rng(11);
  std::uniform_int_distribution<int> coord(0, 3);
  std::vector<float> base(n * dims), queries(m * dims);
  for (float& v : base) v = static_cast<float>(coord(rng));
  for (float& v : queries) v = static_cast<float>(coord(rng));
  for (bool simd : {false, true}) {
    size_t scans = 0;
    check_against_brute_force(base, n, dims, queries, m, k, &scans, simd);
    CHECK(scans > 0);  // ties the screen cannot separate go to the exact scan
  }
}

TEST_CASE("kNN separates near-duplicates below float screening precision") {
  // Clusters of 40 points 1e-4 apart on top of a large offset.
  const size_t clusters = 30, per = 40, dims = 16, k = 8;
  const size_t n = clusters * per;
  std::mt19937 rng(3);
  std::normal_distribution<float> normal;
  std::vector<float> base(n * dims);
  for (size_t c = 0; c < clusters; ++c) {
    std::vector<float> centre(dims);
    for (float& v : centre) v = 100.0f * normal(rng);
    for (size_t p = 0; p < per; ++p)
      for (size_t d = 0; d < dims; ++d) base[(c * per + p) * dims + d] = centre[d] + 1e-4f * normal(rng);
  }
  std::vector<float> queries(base.begin(), base.begin() + 50 * dims);
  for (bool simd : {false, true}) {
    size_t scans = 0;
    check_against_brute_force(base, n, dims, queries, 50, k, &scans, simd);
  }
}

TEST_CASE("kNN exclusion skips rows of the query's own group") {
  const size_t n = 300, dims = 5, k = 4;
  std::mt19937 rng(8);
  std::normal_distribution<float> normal;
  std::vector<float> base(n * dims);
  for (float& v : base) v = normal(rng);
  std::vector<uint32_t> group(n);
  for (size_t i = 0; i < n; ++i) group[i] = static_cast<uint32_t>(i % 3);
  KnnSearcher searcher(base.data(), n, dims);
  KnnScratch scratch;
  std::vector<uint32_t> idx(n * k);
  std::vector<double> dist(n * k);
  searcher.search(base.data(), n, k, KnnExclusion{group.data(), group.data()}, idx.data(), dist.data(), scratch);
  for (size_t r = 0; r < n; ++r) {
    auto want = brute_force(base, n, dims, base.data() + r * dims, k, -1, group.data(), group[r]);
    for (size_t p = 0; p < k; ++p) CHECK(idx[r * k + p] == want[p].second);
  }
}

TEST_CASE("the SIMD screen is used where the CPU has it") {
  std::vector<float> base(40 * 3, 1.0f);
  KnnSearcher portable(base.data(), 40, 3, false);
  CHECK_FALSE(portable.uses_simd_kernel());
  KnnSearcher fast(base.data(), 40, 3, true);
  MESSAGE("SIMD screen kernel: " << std::string(fast.uses_simd_kernel() ? "AVX2+FMA" : "not available"));
}

TEST_CASE("kNN pads with UINT32_MAX and infinity when fewer rows are allowed") {
  std::vector<float> base = {0, 0, 1, 1, 2, 2};
  std::vector<uint32_t> group = {0, 0, 1};
  KnnSearcher searcher(base.data(), 3, 2);
  KnnScratch scratch;
  uint32_t idx[2];
  double dist[2];
  uint32_t qgroup = 0;
  searcher.search(base.data(), 1, 2, KnnExclusion{group.data(), &qgroup}, idx, dist, scratch);
  CHECK(idx[0] == 2);
  CHECK(dist[0] == doctest::Approx(std::sqrt(8.0)));
  CHECK(idx[1] == UINT32_MAX);
  CHECK(std::isinf(dist[1]));
}
