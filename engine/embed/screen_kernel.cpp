#include "engine/embed/screen_kernel.h"

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#define MOCAPDB_SCREEN_AVX2 1
#endif

namespace mocapdb::embed {

std::vector<float> pack_panels(const float* rows, size_t n, size_t dims) {
  const size_t panels = (n + kPanelRows - 1) / kPanelRows;
  std::vector<float> packed(panels * dims * kPanelRows, 0.0f);
  for (size_t j = 0; j < n; ++j) {
    float* panel = packed.data() + (j / kPanelRows) * dims * kPanelRows;
    for (size_t c = 0; c < dims; ++c) panel[c * kPanelRows + j % kPanelRows] = rows[j * dims + c];
  }
  return packed;
}

#ifdef MOCAPDB_SCREEN_AVX2

bool screen_kernel_available() {
  static const bool ok = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return ok;
}

namespace {

// Rows 0 .. R-1 (R <= 4) of q against one panel: a 4 x 16 tile held in
// eight named registers (an array of accumulators would live on the stack).
template <int R>
__attribute__((target("avx2,fma"))) void tile(const float* q, size_t dims, const float* panel, float* g, size_t ld) {
  __m256 a00 = _mm256_setzero_ps(), a01 = a00, a10 = a00, a11 = a00, a20 = a00, a21 = a00, a30 = a00, a31 = a00;
  const float* q0 = q;
  const float* q1 = q + dims;
  const float* q2 = q + 2 * dims;
  const float* q3 = q + 3 * dims;
  for (size_t c = 0; c < dims; ++c) {
    const __m256 b0 = _mm256_loadu_ps(panel + c * kPanelRows);
    const __m256 b1 = _mm256_loadu_ps(panel + c * kPanelRows + 8);
    __m256 x = _mm256_broadcast_ss(q0 + c);
    a00 = _mm256_fmadd_ps(x, b0, a00);
    a01 = _mm256_fmadd_ps(x, b1, a01);
    if constexpr (R > 1) {
      x = _mm256_broadcast_ss(q1 + c);
      a10 = _mm256_fmadd_ps(x, b0, a10);
      a11 = _mm256_fmadd_ps(x, b1, a11);
    }
    if constexpr (R > 2) {
      x = _mm256_broadcast_ss(q2 + c);
      a20 = _mm256_fmadd_ps(x, b0, a20);
      a21 = _mm256_fmadd_ps(x, b1, a21);
    }
    if constexpr (R > 3) {
      x = _mm256_broadcast_ss(q3 + c);
      a30 = _mm256_fmadd_ps(x, b0, a30);
      a31 = _mm256_fmadd_ps(x, b1, a31);
    }
  }
  _mm256_storeu_ps(g, a00);
  _mm256_storeu_ps(g + 8, a01);
  if constexpr (R > 1) {
    _mm256_storeu_ps(g + ld, a10);
    _mm256_storeu_ps(g + ld + 8, a11);
  }
  if constexpr (R > 2) {
    _mm256_storeu_ps(g + 2 * ld, a20);
    _mm256_storeu_ps(g + 2 * ld + 8, a21);
  }
  if constexpr (R > 3) {
    _mm256_storeu_ps(g + 3 * ld, a30);
    _mm256_storeu_ps(g + 3 * ld + 8, a31);
  }
}

}  // namespace

__attribute__((target("avx2,fma"))) void screen_dot_avx2(const float* q, size_t m, size_t dims,
                                                         const float* packed, size_t panel_begin,
                                                         size_t panel_end, float* g, size_t ld) {
  for (size_t p = panel_begin; p < panel_end; ++p) {
    const float* panel = packed + p * dims * kPanelRows;
    float* out = g + (p - panel_begin) * kPanelRows;
    size_t r = 0;
    for (; r + 4 <= m; r += 4) tile<4>(q + r * dims, dims, panel, out + r * ld, ld);
    switch (m - r) {
      case 3: tile<3>(q + r * dims, dims, panel, out + r * ld, ld); break;
      case 2: tile<2>(q + r * dims, dims, panel, out + r * ld, ld); break;
      case 1: tile<1>(q + r * dims, dims, panel, out + r * ld, ld); break;
      default: break;
    }
  }
}

namespace {

__attribute__((target("avx2,fma"))) size_t min_plus_squared_avx2(const float* const* rows, const float* dist,
                                                                  size_t k, size_t n, double* out) {
  size_t i = 0;
  for (; i + 8 <= n; i += 8) {
    __m256 t = _mm256_add_ps(_mm256_set1_ps(dist[0]), _mm256_loadu_ps(rows[0] + i));
    for (size_t p = 1; p < k; ++p) {
      const __m256 cand = _mm256_add_ps(_mm256_set1_ps(dist[p]), _mm256_loadu_ps(rows[p] + i));
      t = _mm256_min_ps(cand, t);  // cand < t ? cand : t, as the scalar loop
    }
    const __m256d lo = _mm256_cvtps_pd(_mm256_castps256_ps128(t));
    const __m256d hi = _mm256_cvtps_pd(_mm256_extractf128_ps(t, 1));
    _mm256_storeu_pd(out + i, _mm256_mul_pd(lo, lo));
    _mm256_storeu_pd(out + i + 4, _mm256_mul_pd(hi, hi));
  }
  return i;
}

}  // namespace

#else

bool screen_kernel_available() { return false; }
void screen_dot_avx2(const float*, size_t, size_t, const float*, size_t, size_t, float*, size_t) {}

#endif

void min_plus_squared(const float* const* rows, const float* dist, size_t k, size_t n, double* out) {
  size_t i = 0;
#ifdef MOCAPDB_SCREEN_AVX2
  if (screen_kernel_available()) i = min_plus_squared_avx2(rows, dist, k, n, out);
#endif
  for (; i < n; ++i) {
    float t = dist[0] + rows[0][i];
    for (size_t p = 1; p < k; ++p) {
      const float cand = dist[p] + rows[p][i];
      t = cand < t ? cand : t;
    }
    out[i] = static_cast<double>(t) * t;
  }
}

}  // namespace mocapdb::embed
