// Dot-product kernel of the kNN screen: g[r * ld + j] = q_r . b_j for a
// block of query rows against base rows packed in panels of kPanelRows
// (panel p, column c holds rows p*kPanelRows .. +kPanelRows-1 contiguously;
// rows past n are zero). An AVX2+FMA version is selected at run time when
// the CPU has it (the portable build targets baseline x86-64, where Eigen's
// GEMM is limited to SSE2); otherwise KnnSearcher uses Eigen.
//
// Also the extension's inner loop (min_plus_squared), dispatched the same way.
//
// Thread-safety: pure functions.
#pragma once

#include <cstddef>
#include <vector>

namespace mocapdb::embed {

inline constexpr size_t kPanelRows = 16;

// True if this CPU runs screen_dot_avx2.
bool screen_kernel_available();

// Packs rows (n x dims, row-major) into panels, zero-padded.
std::vector<float> pack_panels(const float* rows, size_t n, size_t dims);

// q: m x dims row-major; panels [panel_begin, panel_end) of `packed`;
// g: m rows of ld >= (panel_end - panel_begin) * kPanelRows floats.
// REQUIRES: screen_kernel_available().
void screen_dot_avx2(const float* q, size_t m, size_t dims, const float* packed, size_t panel_begin,
                     size_t panel_end, float* g, size_t ld);

// The geodesic through the neighbours, squared (Eq. 3 numerator):
// out[i] = (min_p (dist[p] + rows[p][i]))^2 for i < n, the minimum taken in
// float in neighbour order, then widened to double and squared. k >= 1.
void min_plus_squared(const float* const* rows, const float* dist, size_t k, size_t n, double* out);

}  // namespace mocapdb::embed
