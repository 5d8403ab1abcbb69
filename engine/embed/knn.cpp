#include "engine/embed/knn.h"

#include "engine/embed/screen_kernel.h"

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <limits>

namespace mocapdb::embed {
namespace {

using RowMatrixF = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// Worst-case error of a float screen value |q|^2 + |b|^2 - 2 q.b relative to
// |q|^2 + |b|^2: the dot product of length dims, the rounding of the centred
// copies and of the norms, and the final additions.
float screen_error_factor(size_t dims) {
  return 1.01f * static_cast<float>(dims + 16) * std::numeric_limits<float>::epsilon() * 0.5f;
}

// Bounded max-heap of (key, id): keeps the `capacity` smallest keys.
void heap_offer(float* key, uint32_t* id, size_t& size, size_t capacity, float k, uint32_t j) {
  size_t pos;
  if (size < capacity) {
    pos = size++;
    while (pos > 0) {  // sift up
      size_t parent = (pos - 1) / 2;
      if (key[parent] >= k) break;
      key[pos] = key[parent];
      id[pos] = id[parent];
      pos = parent;
    }
  } else {
    if (!(k < key[0])) return;
    pos = 0;
    for (;;) {  // sift down from the root
      size_t child = 2 * pos + 1;
      if (child >= size) break;
      if (child + 1 < size && key[child + 1] > key[child]) ++child;
      if (key[child] <= k) break;
      key[pos] = key[child];
      id[pos] = id[child];
      pos = child;
    }
  }
  key[pos] = k;
  id[pos] = j;
}

void write_result(const std::pair<double, uint32_t>* best, size_t found, size_t k,
                  uint32_t* out_index, double* out_dist) {
  for (size_t i = 0; i < k; ++i) {
    if (i < found) {
      out_index[i] = best[i].second;
      out_dist[i] = std::sqrt(best[i].first);
    } else {
      out_index[i] = UINT32_MAX;
      out_dist[i] = std::numeric_limits<double>::infinity();
    }
  }
}

}  // namespace

KnnSearcher::KnnSearcher(const float* base, size_t n, size_t dims, bool allow_simd)
    : base_(base), n_(n), dims_(dims), mean_(dims, 0.0f), centred_(n * dims), norms_(n) {
  std::vector<double> sum(dims, 0.0);
  for (size_t j = 0; j < n; ++j)
    for (size_t c = 0; c < dims; ++c) sum[c] += base[j * dims + c];
  for (size_t c = 0; c < dims; ++c) mean_[c] = n ? static_cast<float>(sum[c] / n) : 0.0f;
  for (size_t j = 0; j < n; ++j) {
    double norm = 0;
    for (size_t c = 0; c < dims; ++c) {
      float v = base[j * dims + c] - mean_[c];
      centred_[j * dims + c] = v;
      norm += static_cast<double>(v) * v;
    }
    norms_[j] = static_cast<float>(norm);
    max_norm_ = std::max(max_norm_, norms_[j]);
  }
  static_assert(kBaseBlock % kPanelRows == 0, "base blocks must be whole panels");
  if (allow_simd && screen_kernel_available()) packed_ = pack_panels(centred_.data(), n, dims);
}

double KnnSearcher::exact_distance(const float* q, size_t j) const {
  // Four partial sums in a fixed order: deterministic and pipelined.
  const float* b = base_ + j * dims_;
  double acc[4] = {0, 0, 0, 0};
  size_t c = 0;
  for (; c + 4 <= dims_; c += 4) {
    for (size_t u = 0; u < 4; ++u) {
      double d = static_cast<double>(q[c + u]) - static_cast<double>(b[c + u]);
      acc[u] += d * d;
    }
  }
  for (; c < dims_; ++c) {
    double d = static_cast<double>(q[c]) - static_cast<double>(b[c]);
    acc[0] += d * d;
  }
  return (acc[0] + acc[1]) + (acc[2] + acc[3]);
}

void KnnSearcher::search(const float* queries, size_t m, size_t k, const KnnExclusion& exclusion,
                         uint32_t* out_index, double* out_dist, KnnScratch& scratch) const {
  const bool groups = exclusion.base_group != nullptr && exclusion.query_group != nullptr;
  for (size_t r0 = 0; r0 < m; r0 += kQueryBlock) {
    size_t mb = std::min(kQueryBlock, m - r0);
    search_block(queries + r0 * dims_, mb, k, groups ? exclusion.query_group + r0 : nullptr,
                 groups ? exclusion.base_group : nullptr, out_index + r0 * k, out_dist + r0 * k,
                 scratch);
  }
}

namespace {

constexpr size_t kScreenChunk = 16;

// Whether any of kScreenChunk screened keys max(0, qn + bn - 2 dot) is below
// limit; written without branches so that it vectorises.
bool chunk_has_candidate(float qn, const float* bn, const float* dot, float limit) {
  int any = 0;
  for (size_t j = 0; j < kScreenChunk; ++j) any |= std::max(0.0f, qn + bn[j] - 2.0f * dot[j]) < limit;
  return any != 0;
}

}  // namespace

void KnnSearcher::screen_block(size_t m, size_t base_begin, size_t base_end,
                               const uint32_t* query_group, const uint32_t* base_group,
                               size_t capacity, KnnScratch& s) const {
  std::vector<size_t>& heap_size = s.heap_size;
  const size_t nb = base_end - base_begin;
  size_t ld = nb;
  if (!packed_.empty()) {
    ld = kBaseBlock;
    screen_dot_avx2(s.queries.data(), m, dims_, packed_.data(), base_begin / kPanelRows,
                    (base_end + kPanelRows - 1) / kPanelRows, s.screen.data(), ld);
  } else {
    Eigen::Map<const RowMatrixF> q(s.queries.data(), static_cast<Eigen::Index>(m),
                                   static_cast<Eigen::Index>(dims_));
    Eigen::Map<const RowMatrixF> b(centred_.data() + base_begin * dims_,
                                   static_cast<Eigen::Index>(nb), static_cast<Eigen::Index>(dims_));
    Eigen::Map<RowMatrixF> g(s.screen.data(), static_cast<Eigen::Index>(m),
                             static_cast<Eigen::Index>(nb));
    g.noalias() = q * b.transpose();
  }
  const float* bn = norms_.data() + base_begin;
  for (size_t r = 0; r < m; ++r) {
    const float* row = s.screen.data() + r * ld;
    float* key = s.heap_key.data() + r * capacity;
    uint32_t* id = s.heap_id.data() + r * capacity;
    const float qn = s.query_norms[r];
    for (size_t j0 = 0; j0 < nb; j0 += kScreenChunk) {
      const size_t j1 = std::min(nb, j0 + kScreenChunk);
      // Once the heap is full, most chunks hold no candidate: test the whole
      // chunk branch-free first (the same test as below, so nothing changes).
      if (heap_size[r] == capacity && j1 - j0 == kScreenChunk &&
          !chunk_has_candidate(qn, bn + j0, row + j0, key[0]))
        continue;
      for (size_t j = j0; j < j1; ++j) {
        if (base_group != nullptr && base_group[base_begin + j] == query_group[r]) continue;
        float v = std::max(0.0f, qn + bn[j] - 2.0f * row[j]);
        if (heap_size[r] == capacity && !(v < key[0])) continue;
        heap_offer(key, id, heap_size[r], capacity, v, static_cast<uint32_t>(base_begin + j));
      }
    }
  }
}

void KnnSearcher::search_block(const float* queries, size_t m, size_t k,
                               const uint32_t* query_group, const uint32_t* base_group,
                               uint32_t* out_index, double* out_dist, KnnScratch& s) const {
  const size_t capacity = k + kScreenMargin;
  s.queries.resize(m * dims_);
  s.query_norms.resize(m);
  s.screen.resize(m * kBaseBlock);
  s.heap_key.resize(m * capacity);
  s.heap_id.resize(m * capacity);
  for (size_t r = 0; r < m; ++r) {
    double norm = 0;
    for (size_t c = 0; c < dims_; ++c) {
      float v = queries[r * dims_ + c] - mean_[c];
      s.queries[r * dims_ + c] = v;
      norm += static_cast<double>(v) * v;
    }
    s.query_norms[r] = static_cast<float>(norm);
  }
  s.heap_size.assign(m, 0);
  for (size_t j0 = 0; j0 < n_; j0 += kBaseBlock)
    screen_block(m, j0, std::min(n_, j0 + kBaseBlock), query_group, base_group, capacity, s);

  const float error_factor = screen_error_factor(dims_);
  for (size_t r = 0; r < m; ++r) {
    const float* q = queries + r * dims_;
    const uint32_t group = query_group ? query_group[r] : 0;
    float* key = s.heap_key.data() + r * capacity;
    uint32_t* id = s.heap_id.data() + r * capacity;
    const size_t h = s.heap_size[r];
    if (h == capacity) {
      // Everything outside the heap screened >= key[0]. Safe only if that is
      // provably farther than the k-th best candidate.
      s.kth_keys.assign(key, key + h);
      auto kth = s.kth_keys.begin() + static_cast<std::ptrdiff_t>(k - 1);
      std::nth_element(s.kth_keys.begin(), kth, s.kth_keys.end());
      float bound = error_factor * (s.query_norms[r] + max_norm_);
      if (!(key[0] > *kth + 2.0f * bound)) {
        exact_scan(q, k, group, base_group, out_index + r * k, out_dist + r * k, s);
        continue;
      }
    }
    s.exact.clear();
    for (size_t i = 0; i < h; ++i) s.exact.emplace_back(exact_distance(q, id[i]), id[i]);
    size_t found = std::min(k, h);
    std::partial_sort(s.exact.begin(), s.exact.begin() + static_cast<std::ptrdiff_t>(found),
                      s.exact.end());
    write_result(s.exact.data(), found, k, out_index + r * k, out_dist + r * k);
  }
}

void KnnSearcher::exact_scan(const float* q, size_t k, uint32_t query_group,
                             const uint32_t* base_group, uint32_t* out_index, double* out_dist,
                             KnnScratch& s) const {
  ++s.exact_scans;
  s.exact.clear();
  for (size_t j = 0; j < n_; ++j) {
    if (base_group != nullptr && base_group[j] == query_group) continue;
    s.exact.emplace_back(exact_distance(q, j), static_cast<uint32_t>(j));
  }
  size_t found = std::min(k, s.exact.size());
  std::partial_sort(s.exact.begin(), s.exact.begin() + static_cast<std::ptrdiff_t>(found),
                    s.exact.end());
  write_result(s.exact.data(), found, k, out_index, out_dist);
}

}  // namespace mocapdb::embed
