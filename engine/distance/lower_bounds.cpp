#include "engine/distance/lower_bounds.h"

#include <algorithm>
#include <cmath>
#include <type_traits>

#include "engine/distance/band.h"
#include "engine/distance/dtw.h"

namespace mocapdb::distance {
namespace {

void grow(std::vector<float>& v, size_t n) {
  if (v.size() < n) v.resize(n);
}

// Calls fn(std::integral_constant<uint32_t, D>) with D = dims for the
// compiled-in sizes (loops fully unrolled and vectorised), else D = 0.
template <typename Fn>
auto with_fixed_dims(uint32_t dims, Fn fn) {
  switch (dims) {
    case 4: return fn(std::integral_constant<uint32_t, 4>{});
    case 6: return fn(std::integral_constant<uint32_t, 6>{});
    case 8: return fn(std::integral_constant<uint32_t, 8>{});
    case 10: return fn(std::integral_constant<uint32_t, 10>{});
    case 12: return fn(std::integral_constant<uint32_t, 12>{});
    case 16: return fn(std::integral_constant<uint32_t, 16>{});
    default: return fn(std::integral_constant<uint32_t, 0>{});
  }
}

// Windowed max and min over [t - radius, t + radius] (clipped to the
// sequence), t = 0..frames-1, by van Herk / Gil-Werman: the frames are cut
// into blocks of w = 2 * radius + 1; a window spans at most two blocks, so
// its max is max(suffix max of its first block from its start, prefix max of
// its last block up to its end). Three comparisons per value and direction
// whatever the radius, on whole frames (dimensions in the inner loop,
// vectorised for the compiled-in sizes); the results equal the windowed
// max/min by value (no arithmetic, only selections; where +0 and -0 tie
// either may be returned).
template <uint32_t kDims>
void block_envelope(SeqView s, uint32_t radius, float* upper, float* lower, Workspace& ws) {
  const uint32_t d = kDims > 0 ? kDims : s.dims, n = s.frames;
  const size_t count = static_cast<size_t>(n) * d;
  grow(ws.suffix_max, count);
  grow(ws.suffix_min, count);
  grow(ws.prefix_max, d);
  grow(ws.prefix_min, d);
  float* __restrict hmax = ws.suffix_max.data();
  float* __restrict hmin = ws.suffix_min.data();
  float* __restrict gmax = ws.prefix_max.data();
  float* __restrict gmin = ws.prefix_min.data();
  const uint64_t w = 2 * uint64_t{radius} + 1;
  auto at = [&](uint32_t i) { return static_cast<size_t>(i) * d; };
  // Suffix max/min within each block [start, last].
  for (uint64_t start = 0; start < n; start += w) {
    const uint32_t last = static_cast<uint32_t>(std::min<uint64_t>(start + w - 1, n - 1));
    std::copy(s.frame(last), s.frame(last) + d, hmax + at(last));
    std::copy(s.frame(last), s.frame(last) + d, hmin + at(last));
    for (uint32_t i = last; i-- > start;) {
      const float* __restrict x = s.frame(i);
      const float* __restrict nmax = hmax + at(i + 1);
      const float* __restrict nmin = hmin + at(i + 1);
      float* __restrict omax = hmax + at(i);
      float* __restrict omin = hmin + at(i);
      for (uint32_t k = 0; k < d; ++k) {
        omax[k] = x[k] > nmax[k] ? x[k] : nmax[k];
        omin[k] = x[k] < nmin[k] ? x[k] : nmin[k];
      }
    }
  }
  // Forward: the prefix max/min of the block holding the window's end runs
  // along (the end never moves back).
  int64_t folded = -1;
  for (uint32_t t = 0; t < n; ++t) {
    const uint32_t a = t > radius ? t - radius : 0;
    const uint32_t b = static_cast<uint32_t>(std::min<uint64_t>(uint64_t{t} + radius, n - 1));
    for (; folded < int64_t{b}; ++folded) {
      const uint32_t j = static_cast<uint32_t>(folded + 1);
      const float* __restrict x = s.frame(j);
      if (j % w == 0) {
        for (uint32_t k = 0; k < d; ++k) gmax[k] = gmin[k] = x[k];
      } else {
        for (uint32_t k = 0; k < d; ++k) {
          gmax[k] = x[k] > gmax[k] ? x[k] : gmax[k];
          gmin[k] = x[k] < gmin[k] ? x[k] : gmin[k];
        }
      }
    }
    float* __restrict up = upper + at(t);
    float* __restrict lo = lower + at(t);
    if (a / w != b / w) {  // two blocks: suffix of a's, prefix of b's
      const float* __restrict sa = hmax + at(a);
      const float* __restrict ia = hmin + at(a);
      for (uint32_t k = 0; k < d; ++k) {
        up[k] = sa[k] > gmax[k] ? sa[k] : gmax[k];
        lo[k] = ia[k] < gmin[k] ? ia[k] : gmin[k];
      }
    } else if (a % w == 0) {  // one block from its start: its prefix
      std::copy(gmax, gmax + d, up);
      std::copy(gmin, gmin + d, lo);
    } else {  // one block, not from its start: the window ends at the last frame, the block's end
      std::copy(hmax + at(a), hmax + at(a) + d, up);
      std::copy(hmin + at(a), hmin + at(a) + d, lo);
    }
  }
}

// An envelope over any monotone windows by direct min/max over each,
// dimensions in the inner loop (vectorised for the compiled-in sizes): for
// windows a few frames wide, as LB_Improved's are.
template <uint32_t kDims, typename Rows>
void direct_envelope(SeqView s, uint32_t outputs, Rows window, float* upper, float* lower) {
  const uint32_t d = kDims > 0 ? kDims : s.dims;
  for (uint32_t t = 0; t < outputs; ++t, window.next()) {
    float* __restrict up = upper + static_cast<size_t>(t) * d;
    float* __restrict lo = lower + static_cast<size_t>(t) * d;
    const float* first = s.frame(window.lo());
    for (uint32_t k = 0; k < d; ++k) up[k] = lo[k] = first[k];
    for (uint32_t i = window.lo() + 1; i <= window.hi(); ++i) {
      const float* __restrict x = s.data + static_cast<size_t>(i) * d;
      for (uint32_t k = 0; k < d; ++k) {
        up[k] = x[k] > up[k] ? x[k] : up[k];
        lo[k] = x[k] < lo[k] ? x[k] : lo[k];
      }
    }
  }
}

// Squared distance from frame x to the box [lower, upper], summed in
// dimension order; never exceeds frame_sq_dist(x, y) for y in the box.
// kDims > 0 fixes the dimension at compile time (unrolled).
template <uint32_t kDims = 0>
inline float box_sq_dist(const float* x, const float* upper, const float* lower, uint32_t dims) {
  const uint32_t d = kDims > 0 ? kDims : dims;
  // Branch-free: at most one of the two terms is positive (lower <= upper),
  // so t is exactly x - upper, lower - x or 0.
  float s = 0.0f;
  for (uint32_t k = 0; k < d; ++k) {
    const float above = x[k] - upper[k], below = lower[k] - x[k];
    // Written as selects so the compiler emits maxss, not a branch.
    const float t = (above > 0.0f ? above : 0.0f) + (below > 0.0f ? below : 0.0f);
    s += t * t;
  }
  return s;
}

// The envelope frame whose window covers columns [lo, hi], or -1 if none
// does (window wider than the envelope).
int64_t covering_frame(uint32_t lo, uint32_t hi, uint32_t radius) {
  if (hi - lo > 2 * static_cast<uint64_t>(radius)) return -1;
  const int64_t mid = (int64_t{lo} + hi) / 2;
  return std::clamp<int64_t>(mid, int64_t{hi} - radius, int64_t{lo} + radius);
}

}  // namespace

void envelope(SeqView s, uint32_t radius, float* upper, float* lower, Workspace& ws) {
  with_fixed_dims(s.dims, [&](auto dims) { block_envelope<decltype(dims)::value>(s, radius, upper, lower, ws); });
}

namespace {

// b_frame(j) = frame j of b for j in {0, 1, m - 2, m - 1} (the only ones read).
template <uint32_t kDims, typename BFrame>
double lb_kim_fixed(SeqView a, uint32_t m, BFrame b_frame) {
  const uint32_t n = a.frames, d = kDims > 0 ? kDims : a.dims;
  return lb_kim_from_costs(n, m, [&](uint32_t i, uint32_t j) {
    return static_cast<double>(frame_sq_dist(a.data + static_cast<size_t>(i) * d, b_frame(j), d));
  });
}

}  // namespace

double lb_kim_sq(SeqView a, SeqView b) {
  return with_fixed_dims(a.dims, [&](auto dims) {
    return lb_kim_fixed<decltype(dims)::value>(a, b.frames, [&](uint32_t j) { return b.frame(j); });
  });
}

void covering_frames(uint32_t n, uint32_t m, uint32_t radius, double band, int32_t* out) {
  BandRows window(Band(n, m, band));
  for (uint32_t i = 0; i < n; ++i, window.next()) {
    out[i] = static_cast<int32_t>(covering_frame(window.lo(), window.hi(), radius));
  }
}

namespace {

template <uint32_t kDims>
double lb_keogh_cover_fixed(SeqView x, const int32_t* cover, const float* y_upper,
                            const float* y_lower, double* per_row, double stop_above) {
  const uint32_t d = kDims > 0 ? kDims : x.dims;
  double sum = 0.0;
  for (uint32_t i = 0; i < x.frames; ++i) {
    double term = 0.0;
    if (cover[i] >= 0) {
      const size_t off = static_cast<size_t>(cover[i]) * d;
      term = box_sq_dist<kDims>(x.data + static_cast<size_t>(i) * d, y_upper + off, y_lower + off, d);
    }
    if (per_row != nullptr) per_row[i] = term;
    sum += term;
    if (sum > stop_above) return sum;
  }
  return sum;
}

}  // namespace

double lb_keogh_cover_sq(SeqView x, const int32_t* cover, const float* y_upper, const float* y_lower,
                         double* per_row, double stop_above) {
  return with_fixed_dims(x.dims, [&](auto dims) {
    return lb_keogh_cover_fixed<decltype(dims)::value>(x, cover, y_upper, y_lower, per_row, stop_above);
  });
}

namespace {

template <uint32_t kDims>
double lb_keogh_fixed(SeqView x, uint32_t y_frames, const float* y_upper, const float* y_lower,
                      uint32_t y_radius, double band, double* per_row, double stop_above) {
  BandRows window(Band(x.frames, y_frames, band));
  const uint32_t d = kDims > 0 ? kDims : x.dims;
  double sum = 0.0;
  for (uint32_t i = 0; i < x.frames; ++i, window.next()) {
    const int64_t k = covering_frame(window.lo(), window.hi(), y_radius);
    double term = 0.0;
    if (k >= 0) {
      const size_t off = static_cast<size_t>(k) * d;
      term = box_sq_dist<kDims>(x.frame(i), y_upper + off, y_lower + off, d);
    }
    if (per_row != nullptr) per_row[i] = term;
    sum += term;
    if (sum > stop_above) return sum;
  }
  return sum;
}

}  // namespace

double lb_keogh_sq(SeqView x, uint32_t y_frames, const float* y_upper, const float* y_lower,
                   uint32_t y_radius, double band, double* per_row, double stop_above) {
  return with_fixed_dims(x.dims, [&](auto dims) {
    return lb_keogh_fixed<decltype(dims)::value>(x, y_frames, y_upper, y_lower, y_radius, band, per_row,
                                                 stop_above);
  });
}

namespace {

template <uint32_t kDims>
double lb_improved_fixed(SeqView a, SeqView b, const float* b_upper, const float* b_lower, uint32_t b_radius,
                         double band, double* per_row, Workspace& ws) {
  const uint32_t n = a.frames, d = kDims > 0 ? kDims : a.dims;
  BandRows window(Band(n, b.frames, band));
  grow(ws.projection, static_cast<size_t>(n) * d);
  float* h = ws.projection.data();
  double first = 0.0;
  for (uint32_t i = 0; i < n; ++i, window.next()) {
    const float* ai = a.frame(i);
    float* hi_row = h + static_cast<size_t>(i) * d;
    const int64_t k = covering_frame(window.lo(), window.hi(), b_radius);
    double term = 0.0;
    if (k < 0) {
      std::copy(ai, ai + d, hi_row);  // no box: project onto itself (term 0)
    } else {
      const size_t off = static_cast<size_t>(k) * d;
      term = box_sq_dist<kDims>(ai, b_upper + off, b_lower + off, d);
      for (uint32_t c = 0; c < d; ++c) {
        const float lo = b_lower[off + c], up = b_upper[off + c];
        hi_row[c] = ai[c] > up ? up : (ai[c] < lo ? lo : ai[c]);
      }
    }
    if (per_row != nullptr) per_row[i] = term;
    first += term;
  }
  // Envelope of the projection over each column's exact window of rows.
  const BandRows columns(Band(b.frames, n, band));
  grow(ws.proj_upper, static_cast<size_t>(b.frames) * d);
  grow(ws.proj_lower, static_cast<size_t>(b.frames) * d);
  direct_envelope<kDims>(SeqView{h, n, d}, b.frames, columns, ws.proj_upper.data(), ws.proj_lower.data());
  double second = 0.0;
  for (uint32_t j = 0; j < b.frames; ++j) {
    const size_t off = static_cast<size_t>(j) * d;
    second += box_sq_dist<kDims>(b.frame(j), ws.proj_upper.data() + off, ws.proj_lower.data() + off, d);
  }
  // The split |a-b|^2 >= |a-h|^2 + |h-b|^2 holds exactly in real numbers but
  // float rounding of the three costs can break it by a few ulps per
  // dimension: shrink by a margin far above that error.
  const double margin = 1.0 - std::min(0.5, std::ldexp(static_cast<double>(d) + 2.0, -20));
  return std::max(first, (first + second) * margin);
}

}  // namespace

double lb_improved_sq(SeqView a, SeqView b, const float* b_upper, const float* b_lower, uint32_t b_radius,
                      double band, double* per_row, Workspace& ws) {
  return with_fixed_dims(a.dims, [&](auto dims) {
    return lb_improved_fixed<decltype(dims)::value>(a, b, b_upper, b_lower, b_radius, band, per_row, ws);
  });
}

double lb_improved_sq(SeqView a, SeqView b, const SeqSummary& bs, double band, double* per_row,
                      Workspace& ws) {
  return lb_improved_sq(a, b, bs.upper.data(), bs.lower.data(), bs.envelope_radius, band, per_row, ws);
}

namespace {

double erp_sums_bound(const float* a_sum, float a_norm, const float* b_sum, float b_norm, size_t dims) {
  double diff_sq = 0.0, magnitude = 0.0;
  for (size_t k = 0; k < dims; ++k) {
    const double t = double{a_sum[k]} - double{b_sum[k]};
    diff_sq += t * t;
    magnitude += std::fabs(double{a_sum[k]}) + std::fabs(double{b_sum[k]});
  }
  // Stored sums are floats (relative error <= 2^-24 each, plus summation):
  // subtract a generous 2^-16 of their magnitude so the bound stays exact.
  const double by_sum = std::sqrt(diff_sq) - std::ldexp(magnitude, -16);
  const double norms = std::fabs(double{a_norm} - double{b_norm}) - std::ldexp(double{a_norm} + double{b_norm}, -16);
  return std::max({0.0, by_sum, norms});
}

}  // namespace

double erp_lower_bound(const SeqSummary& a, const SeqSummary& b) {
  return erp_sums_bound(a.frame_sum.data(), a.norm_sum, b.frame_sum.data(), b.norm_sum,
                        std::min(a.frame_sum.size(), b.frame_sum.size()));
}

double erp_lower_bound(const SeqSummary& a, const float* b_frame_sum, float b_norm_sum) {
  return erp_sums_bound(a.frame_sum.data(), a.norm_sum, b_frame_sum, b_norm_sum, a.frame_sum.size());
}

}  // namespace mocapdb::distance
