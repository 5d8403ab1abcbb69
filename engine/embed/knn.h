// Exact Euclidean k-nearest-neighbour search over a fixed set of base rows.
//
// Screening uses blocked float GEMM on mean-centred copies
// (|a|^2 + |b|^2 - 2ab, negatives clamped); the best k + kScreenMargin
// candidates are then re-measured exactly (double, from the original rows)
// and ranked by (exact distance, index), so ties and duplicates give the same
// answer for the same input wherever it sits in a batch. If the float error
// bound cannot separate the candidates from the rest, that query is answered
// by an exact double scan instead: the result is always the exact kNN.
//
// Thread-safety: a KnnSearcher is immutable after construction; search() may
// run concurrently from several threads, each with its own KnnScratch.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace mocapdb::embed {

// Query row r skips base row j when base_group[j] == query_group[r]. Used
// for "k nearest other rows" (groups = row ids) and "nearest row in another
// graph component" (groups = component ids). Both null: nothing is skipped.
struct KnnExclusion {
  const uint32_t* base_group = nullptr;   // n entries
  const uint32_t* query_group = nullptr;  // m entries
};

// Per-thread working memory; reused across calls, grown on demand.
struct KnnScratch {
  std::vector<float> queries;      // centred query block
  std::vector<float> query_norms;
  std::vector<float> screen;       // query block x base block
  std::vector<float> heap_key;     // per query: bounded max-heap of screen values
  std::vector<uint32_t> heap_id;
  std::vector<size_t> heap_size;
  std::vector<float> kth_keys;
  std::vector<std::pair<double, uint32_t>> exact;
  size_t exact_scans = 0;          // queries that needed the exact fallback (statistics)
};

class KnnSearcher {
 public:
  static constexpr size_t kQueryBlock = 64;
  static constexpr size_t kBaseBlock = 1024;
  static constexpr size_t kScreenMargin = 16;

  // base: n x dims row-major, borrowed (must outlive the searcher), finite.
  // allow_simd = false forces the portable Eigen screen (tests run both).
  KnnSearcher(const float* base, size_t n, size_t dims, bool allow_simd = true);

  // True if the screen runs the AVX2+FMA kernel.
  bool uses_simd_kernel() const { return !packed_.empty(); }

  size_t n() const { return n_; }
  size_t dims() const { return dims_; }

  // Exact distance between query row q and base row j (double arithmetic).
  double exact_distance(const float* q, size_t j) const;

  // For each of the m query rows, the k nearest allowed base rows: indices and
  // exact distances, ascending by (distance, index), into out_index[r*k ...]
  // and out_dist[r*k ...]. Rows with fewer than k allowed base rows get the
  // ones there are, padded with index UINT32_MAX and distance +inf.
  // REQUIRES: k >= 1; queries finite, m x dims row-major.
  void search(const float* queries, size_t m, size_t k, const KnnExclusion& exclusion,
              uint32_t* out_index, double* out_dist, KnnScratch& scratch) const;

 private:
  void search_block(const float* queries, size_t m, size_t k, const uint32_t* query_group,
                    const uint32_t* base_group, uint32_t* out_index, double* out_dist,
                    KnnScratch& s) const;
  void screen_block(size_t m, size_t base_begin, size_t base_end, const uint32_t* query_group,
                    const uint32_t* base_group, size_t capacity, KnnScratch& s) const;
  void exact_scan(const float* q, size_t k, uint32_t query_group, const uint32_t* base_group,
                  uint32_t* out_index, double* out_dist, KnnScratch& s) const;

  const float* base_;
  size_t n_;
  size_t dims_;
  std::vector<float> mean_;          // column means of base
  std::vector<float> centred_;       // base - mean, n x dims
  std::vector<float> norms_;         // |base_j - mean|^2
  std::vector<float> packed_;        // centred_ in kernel panels; empty = Eigen screen
  float max_norm_ = 0;
};

}  // namespace mocapdb::embed
