#include "engine/distance/metric_distances.h"

#include <algorithm>
#include <cmath>

#include "engine/distance/band.h"
#include "engine/distance/dtw.h"

namespace mocapdb::distance {
namespace {

template <typename T>
void grow(std::vector<T>& v, size_t n) {
  if (v.size() < n) v.resize(n);
}

float frame_norm(const float* x, uint32_t d) {
  float s = 0.0f;
  for (uint32_t k = 0; k < d; ++k) s += x[k] * x[k];
  return std::sqrt(s);
}

float frame_dist(const float* x, const float* y, uint32_t d) {
  return std::sqrt(frame_sq_dist(x, y, d));
}

double safe_threshold(double abandon_above) {
  return abandon_above < kInfinity ? abandon_above * (1.0 + kBoundSlack) + 1e-300 : kInfinity;
}

}  // namespace

// Abandoning uses, besides the row minimum, a bound on the rest of the
// path: from (i, j) the remaining cost is ERP(a after i, b after j), which by
// the triangle inequality through the empty sequence is at least
// |sum of the remaining ||a_t|| - sum of the remaining ||b_t|| |. Float
// rounding of the norms and distances can break that by a few ulps per
// term, so the bound gives up 2^-16 of the remaining norm mass.
double erp(SeqView a, SeqView b, double abandon_above, Workspace& ws) {
  return erp_banded(a, b, 1.0, abandon_above, ws);  // band 1: every cell
}

// Over the band's cells only (band 1: all of them, erp()). Each DP array remembers the columns
// it last wrote ([written_lo, written_hi]); before a row reuses it, the
// stale entries outside the new window are reset to +inf, so every row
// costs its window, not m.
double erp_banded(SeqView a, SeqView b, double band, double abandon_above, Workspace& ws, float* sq_costs) {
  const uint32_t n = a.frames, m = b.frames, d = a.dims;
  grow(ws.row_prev, m + 1);
  grow(ws.row_cur, m + 1);
  grow(ws.frame_norms, m);
  grow(ws.cost_row, m);
  grow(ws.lb_suffix, m + 1);
  double* prev = ws.row_prev.data();
  double* cur = ws.row_cur.data();
  float* norm_b = ws.frame_norms.data();
  float* cost = ws.cost_row.data();
  double* rest_b = ws.lb_suffix.data();
  // Every frame's norm, as its distance from a zero frame through the
  // vectorised cost kernel: the same floats as frame_norm (the kernel sums
  // (0 - x)^2 = x^2 in dimension order), several frames at a time.
  grow(ws.frame_norms_a, n);
  grow(ws.zero_frame, d);
  float* norm_a = ws.frame_norms_a.data();
  if (m > 0) sq_dist_row(ws.zero_frame.data(), b, 0, m - 1, norm_b);
  sqrt_in_place(norm_b, m);
  if (n > 0) sq_dist_row(ws.zero_frame.data(), a, 0, n - 1, norm_a);
  sqrt_in_place(norm_a, n);
  prev[0] = 0.0;
  for (uint32_t j = 0; j < m; ++j) prev[j + 1] = prev[j] + norm_b[j];
  std::fill(cur, cur + m + 1, kInfinity);
  uint32_t prev_lo = 1, prev_hi = m, cur_lo = 1, cur_hi = 0;  // written column ranges (1-based)
  rest_b[m] = 0.0;
  for (uint32_t j = m; j-- > 0;) rest_b[j] = rest_b[j + 1] + norm_b[j];
  double rest_a = 0.0;
  for (uint32_t i = 0; i < n; ++i) rest_a += norm_a[i];
  const double threshold = safe_threshold(abandon_above);
  const bool abandoning = threshold < kInfinity;
  const Band bd(n, m, band);
  BandRows rows(bd);
  size_t offset = 0;  // into sq_costs
  // The rest-of-path bound of erp() (2^-16 of the norm mass given up).
  const auto rest_bound = [](double ra, double rb) {
    return std::max(std::fabs(ra - rb) - (ra + rb) * 0x1p-16, 0.0);
  };
  for (uint32_t i = 0; i < n; ++i, rows.next()) {
    const uint32_t lo = rows.lo(), hi = rows.hi(), w = hi - lo + 1;
    for (uint32_t x = cur_lo; x <= std::min(cur_hi, lo); ++x) cur[x] = kInfinity;
    for (uint32_t x = std::max(cur_lo, hi + 2); x <= cur_hi; ++x) cur[x] = kInfinity;
    const float* ai = a.frame(i);
    const double gap_a = norm_a[i];
    rest_a -= gap_a;
    float* row = cost;  // row[j - lo] = ||a_i - b_j||
    if (sq_costs != nullptr) {
      row = sq_costs + offset;
      offset += w;
    } else {
      sq_dist_row(ai, b, lo, hi, row);
    }
    sqrt_in_place(row, w);
    cur[0] = prev[0] + gap_a;
    if (abandoning) {  // the row minimum (with the rest bound) in the same pass
      const double ra = std::max(rest_a, 0.0);
      double row_min = cur[0] + rest_bound(ra, rest_b[0]);
      for (uint32_t j = lo; j <= hi; ++j) {
        const double v = std::min({prev[j] + row[j - lo], prev[j + 1] + gap_a, cur[j] + norm_b[j]});
        cur[j + 1] = v;
        row_min = std::min(row_min, v + rest_bound(ra, rest_b[j + 1]));
      }
      ws.cells_ += w;
      if (row_min > threshold) return kInfinity;
    } else {
      for (uint32_t j = lo; j <= hi; ++j)
        cur[j + 1] = std::min({prev[j] + row[j - lo], prev[j + 1] + gap_a, cur[j] + norm_b[j]});
      ws.cells_ += w;
    }
    cur_lo = lo + 1, cur_hi = hi + 1;
    std::swap(prev, cur);
    std::swap(prev_lo, cur_lo);
    std::swap(prev_hi, cur_hi);
  }
  return prev[m];
}

double add_erp_term(SeqView a, SeqView b, const DistanceParams& params, double dtw, double abandon_above,
                    Workspace& ws, float* sq_costs) {
  const double factor = params.erp_factor();
  if (!(factor > 0)) return dtw;
  // The budget is grown by kBoundSlack of the whole threshold: the
  // subtraction's rounding is relative to abandon_above, not to the ERP part,
  // which may be tiny against it (a small weight).
  const double left = abandon_above < kInfinity ? (abandon_above * (1.0 + kBoundSlack) - dtw) / factor : kInfinity;
  const double e = erp_banded(a, b, params.band, left, ws, sq_costs);
  return e < kInfinity ? dtw + factor * e : kInfinity;
}

double erp_scale_for(const std::vector<SeqView>& seqs, double band, size_t pairs) {
  if (seqs.size() < 2) return 0.0;
  Workspace ws;
  std::vector<double> dtw, erp_part;
  uint64_t state = 0x9E3779B97F4A7C15ull;  // splitmix64: fixed, portable
  auto next = [&state] {
    uint64_t z = (state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  };
  for (size_t p = 0; p < pairs; ++p) {
    const size_t x = next() % seqs.size(), y = next() % seqs.size();
    if (x == y) continue;
    const double sq = dtw_squared(seqs[x], seqs[y], band, kInfinity, nullptr, ws);
    dtw.push_back(std::sqrt(sq));
    erp_part.push_back(erp_banded(seqs[x], seqs[y], band, kInfinity, ws));
  }
  if (dtw.empty()) return 0.0;
  auto median = [](std::vector<double>& v) {
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
    return v[v.size() / 2];
  };
  const double e = median(erp_part);
  return e > 0 && std::isfinite(e) ? median(dtw) / e : 0.0;
}

double twed(SeqView a, SeqView b, double nu, double lambda, double abandon_above, Workspace& ws) {
  const uint32_t n = a.frames, m = b.frames, d = a.dims;
  grow(ws.row_prev, m + 1);
  grow(ws.row_cur, m + 1);
  grow(ws.frame_norms, m + 1);
  grow(ws.dist_prev, m + 1);
  grow(ws.dist_cur, m + 1);
  double* prev = ws.row_prev.data();
  double* cur = ws.row_cur.data();
  float* delete_b = ws.frame_norms.data();  // cost of deleting b_j (1-based)
  float* e_prev = ws.dist_prev.data();      // ||x_{i-1} - y_j||, x_0 = y_0 = 0
  float* e_cur = ws.dist_cur.data();
  const double step = nu + lambda;  // time stamps advance by one frame
  e_prev[0] = 0.0f;
  for (uint32_t j = 1; j <= m; ++j) {
    const float* y = b.frame(j - 1);
    delete_b[j] = j == 1 ? frame_norm(y, d) : frame_dist(y, b.frame(j - 2), d);
    e_prev[j] = frame_norm(y, d);
  }
  prev[0] = 0.0;
  for (uint32_t j = 1; j <= m; ++j) prev[j] = kInfinity;
  const double threshold = safe_threshold(abandon_above);
  for (uint32_t i = 1; i <= n; ++i) {
    const float* x = a.frame(i - 1);
    const double delete_a = (i == 1 ? frame_norm(x, d) : frame_dist(x, a.frame(i - 2), d)) + step;
    e_cur[0] = frame_norm(x, d);
    sq_dist_row(x, b, 0, m - 1, e_cur + 1);
    sqrt_in_place(e_cur + 1, m);
    cur[0] = kInfinity;
    // Abandon bound: from (i, j) a path needs at least |(n-i) - (m-j)|
    // deletions to reach (n, m), each costing at least nu + lambda.
    double row_min = kInfinity;
    const double rows_left = double(n) - double(i);
    for (uint32_t j = 1; j <= m; ++j) {
      const double lag = std::fabs(double(i) - double(j));
      const double match = prev[j - 1] + double{e_cur[j]} + double{e_prev[j - 1]} + 2.0 * nu * lag;
      const double del_a = prev[j] + delete_a;
      const double del_b = cur[j - 1] + double{delete_b[j]} + step;
      cur[j] = std::min({match, del_a, del_b});
      const double to_finish = std::fabs(rows_left - (double(m) - double(j))) * step;
      row_min = std::min(row_min, cur[j] + to_finish);
    }
    ws.cells_ += m;
    if (row_min > threshold) return kInfinity;
    std::swap(prev, cur);
    std::swap(e_prev, e_cur);
  }
  return prev[m];
}

void resample_linear(SeqView s, uint32_t length, float* out) {
  const uint32_t d = s.dims;
  const double scale = s.frames > 1 ? double(s.frames - 1) / double(length - 1) : 0.0;
  for (uint32_t k = 0; k < length; ++k) {
    const double pos = k * scale;
    const uint32_t i0 = std::min(static_cast<uint32_t>(pos), s.frames - 1);
    const uint32_t i1 = std::min(i0 + 1, s.frames - 1);
    const double f = pos - i0;
    const float* x0 = s.frame(i0);
    const float* x1 = s.frame(i1);
    for (uint32_t c = 0; c < d; ++c) {
      out[static_cast<size_t>(k) * d + c] = static_cast<float>(x0[c] * (1.0 - f) + x1[c] * f);
    }
  }
}

double euclidean_resampled(SeqView a, SeqView b, uint32_t length, double abandon_above,
                           Workspace& ws) {
  const uint32_t d = a.dims;
  const size_t size = static_cast<size_t>(length) * d;
  grow(ws.resample_a, size);
  grow(ws.resample_b, size);
  resample_linear(a, length, ws.resample_a.data());
  resample_linear(b, length, ws.resample_b.data());
  const double threshold_sq = abandon_threshold_sq(abandon_above);
  double sum = 0.0;
  for (uint32_t k = 0; k < length; ++k) {
    const size_t off = static_cast<size_t>(k) * d;
    sum += frame_sq_dist(ws.resample_a.data() + off, ws.resample_b.data() + off, d);
    if (sum > threshold_sq) {
      ws.cells_ += k + 1;
      return kInfinity;
    }
  }
  ws.cells_ += length;
  return std::sqrt(sum);
}

double erp_banded_reference_full_matrix(SeqView a, SeqView b, double band, std::vector<double>& matrix,
                                        uint64_t* cells) {
  const uint32_t n = a.frames, m = b.frames, d = a.dims;
  const size_t width = static_cast<size_t>(m) + 1;
  matrix.assign((static_cast<size_t>(n) + 1) * width, kInfinity);
  const auto norm = [d](const float* f) {
    double s = 0;
    for (uint32_t k = 0; k < d; ++k) s += double{f[k]} * double{f[k]};
    return std::sqrt(s);
  };
  std::vector<double> gap_b(m);  // b's frame norms, once (the kernel's frame_norms)
  for (uint32_t j = 0; j < m; ++j) gap_b[j] = norm(b.frame(j));
  matrix[0] = 0.0;
  for (uint32_t i = 1; i <= n; ++i) matrix[i * width] = matrix[(i - 1) * width] + norm(a.frame(i - 1));
  for (uint32_t j = 1; j <= m; ++j) matrix[j] = matrix[j - 1] + gap_b[j - 1];
  uint64_t count = 0;
  if (n > 0 && m > 0) {
    const Band window(n, m, band);
    for (uint32_t i = 1; i <= n; ++i) {
      const double gap_a = norm(a.frame(i - 1));
      for (uint32_t j = window.lo(i - 1) + 1; j <= window.hi(i - 1) + 1; ++j) {
        double c = 0;
        for (uint32_t k = 0; k < d; ++k) {
          const double t = double{a.frame(i - 1)[k]} - double{b.frame(j - 1)[k]};
          c += t * t;
        }
        matrix[i * width + j] = std::min({matrix[(i - 1) * width + j - 1] + std::sqrt(c),
                                          matrix[(i - 1) * width + j] + gap_a,
                                          matrix[i * width + j - 1] + gap_b[j - 1]});
        ++count;
      }
    }
  }
  if (cells) *cells = count;
  return matrix[static_cast<size_t>(n) * width + m];
}

}  // namespace mocapdb::distance
