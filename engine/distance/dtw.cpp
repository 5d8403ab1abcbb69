#include "engine/distance/dtw.h"

#include <algorithm>
#include <cmath>
#if defined(__SSE__)
#include <xmmintrin.h>
#endif

#include "engine/distance/band.h"

namespace mocapdb::distance {
namespace {

void grow(std::vector<double>& v, size_t n) {
  if (v.size() < n) v.resize(n);
}
void grow(std::vector<float>& v, size_t n) {
  if (v.size() < n) v.resize(n);
}

// cost[j - lo] = ||a_i - b_j||^2 for j in [lo, hi], b row-major. kDims > 0
// fixes the dimension at compile time (fully unrolled); 0 = runtime b.dims.
template <uint32_t kDims>
void cost_row_major(const float* __restrict ai, SeqView b, uint32_t lo, uint32_t hi,
                    float* __restrict cost) {
  const uint32_t d = kDims > 0 ? kDims : b.dims;
  const float* __restrict bj = b.data + static_cast<size_t>(lo) * d;
  for (uint32_t j = lo; j <= hi; ++j, bj += d) cost[j - lo] = frame_sq_dist(ai, bj, d);
}

using CostFn = void (*)(const float*, SeqView, uint32_t, uint32_t, float*);
CostFn row_major_kernel(uint32_t dims) {
  switch (dims) {
    case 4: return cost_row_major<4>;
    case 6: return cost_row_major<6>;
    case 8: return cost_row_major<8>;
    case 10: return cost_row_major<10>;
    case 12: return cost_row_major<12>;
    case 16: return cost_row_major<16>;
    default: return cost_row_major<0>;
  }
}

// Same sums from b stored dims x frames: the inner loop runs over columns
// and vectorises; the per-cell summation order (dimension 0 first) matches
// frame_sq_dist, so the results are bit-identical.
void cost_transposed(const float* ai, const float* bt, uint32_t m, uint32_t d, uint32_t lo,
                     uint32_t hi, float* __restrict cost) {
  const uint32_t w = hi - lo + 1;
  for (uint32_t j = 0; j < w; ++j) cost[j] = 0.0f;
  for (uint32_t k = 0; k < d; ++k) {
    const float ak = ai[k];
    const float* __restrict bk = bt + static_cast<size_t>(k) * m + lo;
    for (uint32_t j = 0; j < w; ++j) {
      const float t = ak - bk[j];
      cost[j] += t * t;
    }
  }
}

void transpose(SeqView b, float* out) {
  for (uint32_t j = 0; j < b.frames; ++j) {
    const float* f = b.frame(j);
    for (uint32_t k = 0; k < b.dims; ++k) out[static_cast<size_t>(k) * b.frames + j] = f[k];
  }
}

// One DP row: cur[j+1] = cost + min(D(i-1,j-1), D(i-1,j), D(i,j-1)).
// Returns the row minimum.
double dp_row(const double* __restrict prev, double* __restrict cur, const float* cost, uint32_t lo,
              uint32_t hi) {
  double left = kInfinity;  // D(i, lo-1): outside the band
  cur[lo] = kInfinity;
  double row_min = kInfinity;
  for (uint32_t j = lo; j <= hi; ++j) {
    const double best = std::min(std::min(prev[j], prev[j + 1]), left);
    left = best + static_cast<double>(cost[j - lo]);
    cur[j + 1] = left;
    row_min = std::min(row_min, left);
  }
  return row_min;
}

}  // namespace

void sq_dist_row(const float* ai, SeqView b, uint32_t lo, uint32_t hi, float* out) {
  row_major_kernel(b.dims)(ai, b, lo, hi, out);
}

void sqrt_in_place(float* v, uint32_t count) {
  uint32_t t = 0;
#if defined(__SSE__)
  for (; t + 4 <= count; t += 4) _mm_storeu_ps(v + t, _mm_sqrt_ps(_mm_loadu_ps(v + t)));
#endif
  for (; t < count; ++t) v[t] = std::sqrt(v[t]);
}

double dtw_squared(SeqView a, SeqView b, double band, double abandon_sq, const double* lb_suffix,
                   Workspace& ws, CostLayout layout, float** kept_costs) {
  const uint32_t n = a.frames, m = b.frames;
  const Band rule(n, m, band);
  BandRows window(rule);
  bool keep_costs = false;
  if (kept_costs != nullptr) {
    size_t total = 0;
    BandRows count(rule);
    for (uint32_t i = 0; i < n; ++i, count.next()) total += count.hi() - count.lo() + 1;
    keep_costs = total <= ws.max_kept_costs;
    if (keep_costs) grow(ws.band_costs, total);
    *kept_costs = keep_costs ? ws.band_costs.data() : nullptr;
  }
  grow(ws.row_prev, m + 1);
  grow(ws.row_cur, m + 1);
  grow(ws.cost_row, m);
  double* prev = ws.row_prev.data();
  double* cur = ws.row_cur.data();
  std::fill(prev, prev + m + 1, kInfinity);
  std::fill(cur, cur + m + 1, kInfinity);
  prev[0] = 0.0;  // D(-1, -1): the path starts at (0, 0)
  const float* bt = nullptr;
  if (layout == CostLayout::kTransposed) {
    grow(ws.transposed, static_cast<size_t>(m) * b.dims);
    transpose(b, ws.transposed.data());
    bt = ws.transposed.data();
  }
  float* cost = ws.cost_row.data();
  const CostFn row_major = row_major_kernel(b.dims);
  uint64_t cells = 0;
  for (uint32_t i = 0; i < n; ++i, window.next()) {
    const uint32_t lo = window.lo(), hi = window.hi();
    if (keep_costs) cost = ws.band_costs.data() + cells;
    if (bt != nullptr) {
      cost_transposed(a.frame(i), bt, m, b.dims, lo, hi, cost);
    } else {
      row_major(a.frame(i), b, lo, hi, cost);
    }
    const double row_min = dp_row(prev, cur, cost, lo, hi);
    cells += hi - lo + 1;
    const double rest = lb_suffix != nullptr ? lb_suffix[i + 1] : 0.0;
    if (row_min + rest > abandon_sq) {
      ws.cells_ += cells;
      return kInfinity;
    }
    std::swap(prev, cur);
  }
  ws.cells_ += cells;
  return prev[m];
}

double dtw_reference_full_matrix(SeqView a, SeqView b, double band, std::vector<double>& matrix, uint64_t* cells) {
  const uint32_t n = a.frames, m = b.frames;
  if (cells) *cells = 0;
  if (n == 0 || m == 0) return kInfinity;
  matrix.assign(static_cast<size_t>(n) * m, kInfinity);
  const Band window(n, m, band);
  uint64_t count = 0;
  for (uint32_t i = 0; i < n; ++i) {
    for (uint32_t j = window.lo(i); j <= window.hi(i); ++j) {
      double c = 0;
      for (uint32_t k = 0; k < a.dims; ++k) {
        const double t = double{a.frame(i)[k]} - double{b.frame(j)[k]};
        c += t * t;
      }
      double best = (i == 0 && j == 0) ? 0.0 : kInfinity;
      if (i > 0) best = std::min(best, matrix[static_cast<size_t>(i - 1) * m + j]);
      if (j > 0) best = std::min(best, matrix[static_cast<size_t>(i) * m + j - 1]);
      if (i > 0 && j > 0) best = std::min(best, matrix[static_cast<size_t>(i - 1) * m + j - 1]);
      matrix[static_cast<size_t>(i) * m + j] = best + c;
      ++count;
    }
  }
  if (cells) *cells = count;
  return std::sqrt(matrix[static_cast<size_t>(n) * m - 1]);
}

}  // namespace mocapdb::distance
