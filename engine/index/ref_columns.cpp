// make_ref_columns (see dri_query.h), the check that a copy fits its index,
// and the block bound kernel over the columns (bounds.h).
#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <string>

#include "engine/index/bounds.h"
#include "engine/index/query_common.h"

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define MOCAPDB_BOUNDS_AVX2 1
#endif

namespace mocapdb::index {
namespace {

// The kernel: elementwise over a fixed-size block, so it vectorises at -O2.
inline __attribute__((always_inline)) void bounds_block_body(const RefColumns& cols, const float* query, size_t first,
                                                             double slack, float* lb, float* ub) {
  constexpr size_t kB = RefColumns::kBlock;
  // lb_term(q, x) = |q - x| - s max(q, x) - margin (q + x), with
  // max(q, x) = (q + x + |q - x|) / 2: |q - x| (1 - s/2) - (q + x) (s/2 + margin).
  const float c_abs = static_cast<float>(1 - slack / 2), c_sum = static_cast<float>(slack / 2 + kRoundingMargin);
  const float factor = static_cast<float>(ub_factor(slack));
  alignas(32) float l[kB], u[kB];  // locals: provably unaliased, so the loop vectorises
  for (size_t i = 0; i < kB; ++i) {
    l[i] = -std::numeric_limits<float>::infinity();
    u[i] = std::numeric_limits<float>::infinity();
  }
  const float* base = cols.dist.data() + first;
  const size_t stride = cols.stride, refs = cols.refs;
  for (size_t j = 0; j < refs; ++j) {
    const float q = query[j];
    const float* col = base + j * stride;
    for (size_t i = 0; i < kB; ++i) {
      const float x = col[i], sum = q + x;
      l[i] = std::max(l[i], std::fabs(q - x) * c_abs - sum * c_sum);
      u[i] = std::min(u[i], sum * factor);
    }
  }
  std::memcpy(lb, l, sizeof l);
  std::memcpy(ub, u, sizeof u);
}

void bounds_block_generic(const RefColumns& cols, const float* query, size_t first, double slack, float* lb,
                          float* ub) {
  bounds_block_body(cols, query, first, slack, lb, ub);
}

#ifdef MOCAPDB_BOUNDS_AVX2
__attribute__((target("avx2"))) void bounds_block_avx2(const RefColumns& cols, const float* query, size_t first,
                                                       double slack, float* lb, float* ub) {
  bounds_block_body(cols, query, first, slack, lb, ub);
}
#endif

}  // namespace

void bounds_block(const RefColumns& cols, const float* query, size_t first, double slack, float* lb, float* ub) {
#ifdef MOCAPDB_BOUNDS_AVX2
  static const bool avx2 = __builtin_cpu_supports("avx2");
  if (avx2) return bounds_block_avx2(cols, query, first, slack, lb, ub);
#endif
  bounds_block_generic(cols, query, first, slack, lb, ub);
}

RefColumns make_ref_columns(const DriIndex& idx) {
  RefColumns c;
  c.rows = idx.rows.size();
  c.refs = idx.references.size();
  c.stride = (c.rows + RefColumns::kBlock - 1) / RefColumns::kBlock * RefColumns::kBlock;
  c.ids.resize(c.rows);
  c.dist.assign(c.refs * c.stride, 0.0f);
  c.hub.resize(c.rows);
  for (size_t i = 0; i < c.rows; ++i) {
    const ClipRow& row = idx.rows[i];
    c.ids[i] = row.clip;
    c.hub[i] = static_cast<float>(hub_radius(idx, row));
    c.hub_max = std::max(c.hub_max, c.hub[i]);
    const size_t m = std::min(row.ref_dist.size(), c.refs);  // check_invariants: always M
    for (size_t j = 0; j < m; ++j) c.dist[j * c.stride + i] = row.ref_dist[j];
  }
  return c;
}

Status check_columns(const DriIndex& idx, const RefColumns& c) {
  if (c.rows != idx.rows.size() || c.refs != idx.references.size() || c.ids.size() != c.rows ||
      c.dist.size() != c.refs * c.stride || c.stride % RefColumns::kBlock != 0 || c.stride < c.rows ||
      c.hub.size() != c.rows) {
    return Status::InvalidArgument("reference columns (" + std::to_string(c.rows) + " rows x " +
                                   std::to_string(c.refs) + ") were not made from this index (" +
                                   std::to_string(idx.rows.size()) + " rows x " +
                                   std::to_string(idx.references.size()) + ")");
  }
  return Status::OK();
}

}  // namespace mocapdb::index
