#include "engine/distance/subsequence.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <tuple>

#include "engine/distance/dtw.h"

#if defined(__SSE2__)
#include <emmintrin.h>
#endif
#include "engine/distance/scan_workers.h"

namespace mocapdb::distance {
namespace {

template <typename T>
void grow(std::vector<T>& v, size_t n) {
  if (v.size() < n) v.resize(n);
}

#if defined(__SSE2__)
// mask ? a : b, lane by lane.
inline __m128d select(__m128d mask, __m128d a, __m128d b) { return _mm_or_pd(_mm_and_pd(mask, a), _mm_andnot_pd(mask, b)); }
// Two floats (unaligned) into the low half, for _mm_cvtps_pd (through the
// 8-byte integer load, which GCC and Clang implement as an unaligned,
// may-alias access).
inline __m128 load2(const float* p) {
  return _mm_castsi128_ps(_mm_loadl_epi64(reinterpret_cast<const __m128i_u*>(p)));
}
#endif

bool hit_less(const SubsequenceHit& x, const SubsequenceHit& y) {
  if (x.match.distance != y.match.distance) return x.match.distance < y.match.distance;
  if (x.id != y.id) return x.id < y.id;
  return x.match.begin < y.match.begin;
}

// The greedy choice of non-overlapping ends among those with D <= thr_sq:
// last row `d`, begins `s`, m ends.
void pick_matches(const double* d, const double* s, uint32_t m, double thr_sq, uint32_t max_matches,
                  std::vector<uint32_t>& order, std::vector<SubsequenceMatch>& out, std::vector<double>& out_sq) {
  out_sq.clear();
  if (max_matches == 1) {
    uint32_t best = m;
    for (uint32_t j = 0; j < m; ++j)
      if (d[j] <= thr_sq && d[j] < kInfinity && (best == m || d[j] < d[best])) best = j;
    if (best < m) {
      out.push_back({static_cast<uint32_t>(s[best]), best + 1, std::sqrt(d[best])});
      out_sq.push_back(d[best]);
    }
    return;
  }
  order.clear();
  for (uint32_t j = 0; j < m; ++j)
    if (d[j] <= thr_sq && d[j] < kInfinity) order.push_back(j);
  std::sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) { return d[a] < d[b] || (d[a] == d[b] && a < b); });
  for (uint32_t j : order) {
    const uint32_t begin = static_cast<uint32_t>(s[j]), end = j + 1;
    bool overlaps = false;
    for (const SubsequenceMatch& kept : out) overlaps = overlaps || (begin < kept.end && kept.begin < end);
    if (overlaps) continue;
    out.push_back({begin, end, std::sqrt(d[j])});
    out_sq.push_back(d[j]);
    if (out.size() == max_matches) break;
  }
}

// The box bounds and the DP's frame costs (sq_dist_row) sum floats in
// different loops, both without FMA contraction (CMakeLists.txt): each box
// term is then at most the frame's term and both sums run in the same
// order, so no margin is needed; a bound is still taken this much lower
// before it is compared, a margin against a fused build (a compiler or
// flags that contract anyway round by under n x 2^-24 relative for n dims
// at worst, 6e-5 at 1 024).
constexpr double kBoxRounding = 1.0 - 1e-4;

// Sum over q's frames of the squared distance from the frame to the box
// [lo, hi] (dims values each): no path can cost less than this when every
// stored frame lies in the box (each query frame is costed once).
double box_distance_sum(SeqView q, const float* lo, const float* hi) {
  const uint32_t dims = q.dims;
  double sum = 0;
  for (uint32_t t = 0; t < q.frames; ++t) {
    const float* f = q.data + static_cast<size_t>(t) * dims;
    float row = 0;
    for (uint32_t k = 0; k < dims; ++k) {
      const float e = f[k] < lo[k] ? lo[k] - f[k] : f[k] > hi[k] ? f[k] - hi[k] : 0.0f;
      row += e * e;
    }
    sum += row;
  }
  return sum;
}

// The box of s's frames (into `box`: lo then hi) and its bound.
double box_bound(SeqView q, SeqView s, std::vector<float>& box) {
  const uint32_t dims = s.dims;
  grow(box, 2 * static_cast<size_t>(dims));
  float* lo = box.data();
  float* hi = lo + dims;
  std::copy_n(s.data, dims, lo);
  std::copy_n(s.data, dims, hi);
  for (uint32_t t = 1; t < s.frames; ++t) {
    const float* f = s.data + static_cast<size_t>(t) * dims;
    for (uint32_t k = 0; k < dims; ++k) {
      lo[k] = std::min(lo[k], f[k]);
      hi[k] = std::max(hi[k], f[k]);
    }
  }
  return box_distance_sum(q, lo, hi);
}

// The chunk bound, for stored sequences much longer than the query. Cut s
// into chunks of kChunkFrames frames, each with the box of its frames, and
// let b(i, c) be query frame i's squared distance to chunk c's box. A path
// visits stored frames j(0) <= ... <= j(n-1) with steps of 0, 1 or 2 frames,
// so its chunks c(i) = j(i) / kChunkFrames advance by 0 or 1 per row, and
//   L(i, c) = b(i, c) + min(L(i-1, c), L(i-1, c-1)),  L(-1, c) = 0
// bounds from below every path ending (at row n-1) in chunk c. Only the
// stored frames that a match ending in a chunk with L(n-1, c) under the
// threshold can use (2 (n-1) frames before the chunk, at most) go through
// the exact DP: in those windows every cell a path to such an end passes
// has its exact value and choice, and every other end costs more than the
// threshold both in the window and in the whole sequence.
constexpr uint32_t kChunkFrames = 8;
// Below this many frames per query frame the windows would cover most of s.
constexpr uint32_t kChunkMinRatio = 4;

struct ChunkWorkspace {
  std::vector<float> box;            // lo then hi, [dims][chunks] each
  std::vector<float> bound;          // b(i, .)
  std::vector<float> take_box;       // lo[dims], hi[dims] of the whole take
  std::vector<double> prev, cur;     // L of rows i-1, i
  std::vector<uint32_t> start_prev, start_cur;  // the earliest start chunk under the threshold
  std::vector<std::pair<uint32_t, uint32_t>> windows;  // [begin, end) of s
  std::vector<SubsequenceMatch> matches;
  // Every window's matches: (D, end, index into all), D the squared distance
  // (its square root may tie where D does not).
  std::vector<std::tuple<double, uint32_t, uint32_t>> order;
  std::vector<SubsequenceMatch> all;
};

// Fills cw.windows with the merged stored-frame windows holding every match
// that may cost at most thr (squared); empty when none may.
void chunk_windows(SeqView q, SeqView s, double thr, ChunkWorkspace& cw) {
  const uint32_t dims = s.dims, n = q.frames;
  const uint32_t chunks = (s.frames + kChunkFrames - 1) / kChunkFrames;
  // Boxes dimension-major (lo[k * chunks + c], then hi), so that the
  // per-frame bounds below run across chunks and vectorise.
  const size_t plane = static_cast<size_t>(dims) * chunks;
  grow(cw.box, 2 * plane);
  float* lo = cw.box.data();
  float* hi = lo + plane;
  for (uint32_t c = 0; c < chunks; ++c) {
    const uint32_t first = c * kChunkFrames, last = std::min(s.frames, first + kChunkFrames);
    for (uint32_t k = 0; k < dims; ++k) {
      float l = s.data[static_cast<size_t>(first) * dims + k], h = l;
      for (uint32_t t = first + 1; t < last; ++t) {
        const float v = s.data[static_cast<size_t>(t) * dims + k];
        l = std::min(l, v);
        h = std::max(h, v);
      }
      lo[k * static_cast<size_t>(chunks) + c] = l;
      hi[k * static_cast<size_t>(chunks) + c] = h;
    }
  }
  // The take's box, folded from the chunks': the cheap bound first.
  cw.windows.clear();
  grow(cw.take_box, 2 * static_cast<size_t>(dims));
  for (uint32_t k = 0; k < dims; ++k) {
    cw.take_box[k] = *std::min_element(lo + k * static_cast<size_t>(chunks), lo + (k + 1) * static_cast<size_t>(chunks));
    cw.take_box[dims + k] =
        *std::max_element(hi + k * static_cast<size_t>(chunks), hi + (k + 1) * static_cast<size_t>(chunks));
  }
  const double bound_thr = thr / kBoxRounding;  // a bound above it: no path within thr
  if (box_distance_sum(q, cw.take_box.data(), cw.take_box.data() + dims) > bound_thr) return;
  grow(cw.bound, chunks);
  grow(cw.prev, chunks);
  grow(cw.cur, chunks);
  grow(cw.start_prev, chunks);
  grow(cw.start_cur, chunks);
  float* bound = cw.bound.data();
  for (uint32_t i = 0; i < n; ++i) {
    const float* f = q.data + static_cast<size_t>(i) * dims;
    std::fill_n(bound, chunks, 0.0f);
    for (uint32_t k = 0; k < dims; ++k) {  // the frame's squared distance to every box, a dimension at a time
      const float v = f[k];
      const float* l = lo + k * static_cast<size_t>(chunks);
      const float* h = hi + k * static_cast<size_t>(chunks);
      uint32_t c = 0;
#if defined(__SSE2__)
      // GCC 12's -O2 cost model leaves this loop scalar; the same operations
      // four chunks at a time (max is exact: the sums are the scalar loop's).
      const __m128 v4 = _mm_set1_ps(v), zero = _mm_setzero_ps();
      for (; c + 4 <= chunks; c += 4) {
        const __m128 e = _mm_max_ps(_mm_max_ps(_mm_sub_ps(_mm_loadu_ps(l + c), v4), _mm_sub_ps(v4, _mm_loadu_ps(h + c))), zero);
        _mm_storeu_ps(bound + c, _mm_add_ps(_mm_loadu_ps(bound + c), _mm_mul_ps(e, e)));
      }
#endif
      for (; c < chunks; ++c) {
        const float e = std::max(std::max(l[c] - v, v - h[c]), 0.0f);
        bound[c] += e * e;
      }
    }
    double* cur = cw.cur.data();
    uint32_t* start = cw.start_cur.data();
    if (i == 0) {
      for (uint32_t c = 0; c < chunks; ++c) {
        cur[c] = static_cast<double>(bound[c]);
        start[c] = c;
      }
    } else {
      // The earliest chunk a path under the threshold through (i, c) can
      // start in: over the predecessors that some such path may pass (their
      // bound plus b within it), so never later than any real one's.
      const double* prev = cw.prev.data();
      const uint32_t* start_prev = cw.start_prev.data();
      for (uint32_t c = 0; c < chunks; ++c) {
        const double bc = static_cast<double>(bound[c]);
        const double stay = prev[c], step = c == 0 ? kInfinity : prev[c - 1];
        cur[c] = bc + std::min(stay, step);
        uint32_t from = c;
        if (stay + bc <= bound_thr) from = std::min(from, start_prev[c]);
        if (c > 0 && step + bc <= bound_thr) from = std::min(from, start_prev[c - 1]);
        start[c] = from;
      }
    }
    std::swap(cw.prev, cw.cur);
    std::swap(cw.start_prev, cw.start_cur);
  }
  const uint32_t reach = 2 * (n - 1);  // stored frames a path spans before its end, at most
  for (uint32_t c = 0; c < chunks; ++c) {
    if (cw.prev[c] > bound_thr) continue;
    const uint32_t first = c * kChunkFrames;
    const uint32_t begin = std::max(first > reach ? first - reach : 0, cw.start_prev[c] * kChunkFrames);
    cw.windows.emplace_back(begin, std::min(s.frames, first + kChunkFrames));
  }
  // Merged where they overlap or touch (begins need not grow with c).
  std::sort(cw.windows.begin(), cw.windows.end());
  size_t kept = 0;
  for (size_t w = 0; w < cw.windows.size(); ++w) {
    if (kept > 0 && cw.windows[w].first <= cw.windows[kept - 1].second)
      cw.windows[kept - 1].second = std::max(cw.windows[kept - 1].second, cw.windows[w].second);
    else
      cw.windows[kept++] = cw.windows[w];
  }
  cw.windows.resize(kept);
}

struct Worker {
  SubsequenceWorkspace ws;
  ChunkWorkspace chunk;
  std::vector<SubsequenceMatch> matches;
  std::vector<float> box;
  std::vector<SubsequenceHit> hits;
  uint64_t pruned = 0, computed = 0, abandoned = 0;
};

// Whether s goes through the chunk bound (a threshold, and long enough).
// (A finite limit whose square overflows bounds nothing: no chunk bound.)
bool chunked(SeqView q, SeqView s, double limit) {
  return abandon_threshold_sq(limit) < kInfinity && s.frames >= kChunkMinRatio * q.frames &&
         s.frames >= 4 * kChunkFrames;
}

// The matches of q in s under `limit` into w.matches, as subsequence_matches
// finds them; through the chunk bound's windows when chunked() (REQUIRES:
// w.chunk.windows from chunk_windows() under `limit` then). Windows are
// disjoint, so no two of their matches overlap, and the greedy choice over
// s is the best max_matches of the windows' own choices.
bool match_sequence(SeqView q, SeqView s, double limit, uint32_t max_matches, Worker& w) {
  if (!chunked(q, s, limit)) return subsequence_matches(q, s, limit, max_matches, true, w.ws, w.matches);
  ChunkWorkspace& cw = w.chunk;
  cw.all.clear();
  cw.order.clear();
  for (const auto& [begin, end] : cw.windows) {
    const SeqView part{s.data + static_cast<size_t>(begin) * s.dims, end - begin, s.dims};
    if (!subsequence_matches(q, part, limit, max_matches, true, w.ws, cw.matches)) continue;
    for (size_t k = 0; k < cw.matches.size(); ++k) {
      SubsequenceMatch m = cw.matches[k];
      m.begin += begin;
      m.end += begin;
      cw.order.emplace_back(w.ws.out_sq[k], m.end, static_cast<uint32_t>(cw.all.size()));
      cw.all.push_back(m);
    }
  }
  std::sort(cw.order.begin(), cw.order.end());  // (D, end): pick_matches's order
  w.matches.clear();
  for (size_t k = 0; k < cw.order.size() && k < max_matches; ++k) w.matches.push_back(cw.all[std::get<2>(cw.order[k])]);
  return !w.matches.empty();
}

// Visits every eligible sequence; `threshold()` is the current bound on the
// distances still wanted, `accept(worker, hit)` takes each match under it.
template <typename Threshold, typename Accept>
std::vector<Worker> visit(const SequenceSet& set, SeqView q, const SubsequenceOptions& sub, const ScanOptions& options,
                          size_t* eligible_count, Threshold threshold, Accept accept) {
  const std::vector<uint32_t> eligible = eligible_indices(set, options);
  *eligible_count = eligible.size();
  // Work by DP cells, not candidates: a few long takes are worth every core
  // (one candidate of the whole-clip scans is ~1 000-2 000 cells), claimed
  // one at a time when they are that long.
  uint64_t cells = 0;
  for (uint32_t i : eligible) cells += uint64_t{set.view(i).frames} * q.frames;
  constexpr uint64_t kCellsPerCandidate = 2000;
  std::vector<Worker> workers(thread_count(options, std::max<uint64_t>(eligible.size(), cells / kCellsPerCandidate)));
  const size_t block = eligible.empty() || cells / eligible.size() < 16 * kCellsPerCandidate ? kBlock : 1;
  std::atomic<size_t> next{0};
  run_workers(options, static_cast<int>(workers.size()), [&](int w) {
    Worker& me = workers[w];
    for (size_t b = next.fetch_add(block); b < eligible.size(); b = next.fetch_add(block)) {
      for (size_t c = b; c < std::min(b + block, eligible.size()); ++c) {
        const uint32_t i = eligible[c];
        const SeqView s = set.view(i);
        const double limit = sub.naive ? kInfinity : threshold(me);
        // Shorter than half the query: no path fits (the slope is at most 2).
        bool skip = 2 * static_cast<uint64_t>(s.frames) < q.frames;
        if (!skip && !sub.naive && limit < kInfinity) {
          // A long take: the chunk bound (tighter than its box; no window
          // left = no DP). Otherwise the box of its frames.
          if (chunked(q, s, limit)) {
            chunk_windows(q, s, abandon_threshold_sq(limit), me.chunk);
            skip = me.chunk.windows.empty();
          } else {
            skip = box_bound(q, s, me.box) * kBoxRounding > abandon_threshold_sq(limit);
          }
        }
        if (skip) {
          ++me.pruned;
          continue;
        }
        ++me.computed;
        const bool found = sub.naive ? subsequence_matches(q, s, limit, sub.matches_per_sequence, false, me.ws, me.matches)
                                     : match_sequence(q, s, limit, sub.matches_per_sequence, me);
        if (!found) {
          ++me.abandoned;
          continue;
        }
        for (const SubsequenceMatch& m : me.matches) accept(me, SubsequenceHit{set.id(i), m});
      }
    }
  });
  return workers;
}

std::vector<SubsequenceHit> finish(std::vector<Worker>& workers, size_t eligible, size_t limit,
                                   std::chrono::steady_clock::time_point start, ScanStats* stats) {
  std::vector<SubsequenceHit> all;
  for (Worker& w : workers) all.insert(all.end(), w.hits.begin(), w.hits.end());
  std::sort(all.begin(), all.end(), hit_less);
  if (all.size() > limit) all.resize(limit);
  if (stats != nullptr) {
    *stats = ScanStats{};
    stats->candidates = eligible;
    for (const Worker& w : workers) {
      stats->pruned_by_lower_bound += w.pruned;
      stats->distances_computed += w.computed;
      stats->distances_abandoned += w.abandoned;
      stats->cells += w.ws.cells;
    }
    stats->seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  }
  return all;
}

bool usable(const SequenceSet& set, SeqView q, const SubsequenceOptions& sub) {
  return q.dims == set.dims() && check_sequence(q).ok() && sub.matches_per_sequence >= 1;
}

}  // namespace

bool subsequence_matches(SeqView q, SeqView s, double abandon_above, uint32_t max_matches, bool abandon,
                         SubsequenceWorkspace& ws, std::vector<SubsequenceMatch>& out) {
  out.clear();
  const uint32_t n = q.frames, m = s.frames, dims = q.dims;
  if (n == 0 || m == 0) return false;
  for (auto* v : {&ws.d0, &ws.d1, &ws.d2}) grow(*v, m);
  for (auto* v : {&ws.s0, &ws.s1, &ws.s2}) grow(*v, m);
  grow(ws.cost, m);
  grow(ws.cost_prev, m);
  const double thr = abandon ? abandon_threshold_sq(abandon_above) : kInfinity;
  double prev_min = 0;  // row -1: D = 0 everywhere
  for (uint32_t i = 0; i < n; ++i) {
    sq_dist_row(q.data + static_cast<size_t>(i) * dims, s, 0, m - 1, ws.cost.data());
    const float* c = ws.cost.data();
    const float* cp = ws.cost_prev.data();
    double* d = ws.d0.data();
    double* st = ws.s0.data();
    const double* d1 = ws.d1.data();
    const double* d2 = ws.d2.data();
    const double* s1 = ws.s1.data();
    const double* s2 = ws.s2.data();
    double row_min = kInfinity;
    if (i == 0) {
      for (uint32_t j = 0; j < m; ++j) {
        d[j] = c[j];
        st[j] = static_cast<double>(j);
        row_min = std::min(row_min, d[j]);
      }
    } else {
      // Columns 0 and 1 (steps that would start left of the take) and row 1
      // (the (2,1) step from row -1) by the general rule; the rest two
      // columns at a time where SSE2 is available (every x86-64 build).
      const auto cell = [&](uint32_t j) {
        double best = kInfinity, from = 0;
        if (j >= 1) {
          best = d1[j - 1];
          from = s1[j - 1];
        }
        if (j >= 2 && d1[j - 2] < best) {
          best = d1[j - 2];
          from = s1[j - 2];
        }
        // (2,1): from row i-2 (row -1 when i == 1: the match begins at j).
        const double v21 = i == 1 ? static_cast<double>(cp[j])
                                  : j >= 1 ? d2[j - 1] + static_cast<double>(cp[j]) : kInfinity;
        if (v21 < best) {
          best = v21;
          from = i == 1 ? static_cast<double>(j) : s2[j - 1];
        }
        d[j] = static_cast<double>(c[j]) + best;
        st[j] = from;
        row_min = std::min(row_min, d[j]);
      };
      const uint32_t general = i == 1 ? m : std::min<uint32_t>(m, 2);
      for (uint32_t j = 0; j < general; ++j) cell(j);
      size_t j = general;
#if defined(__SSE2__)
      // Two columns at a time: the three candidates compared, the smaller
      // one's value and begin kept by mask (the same choice, tie for tie,
      // as the scalar loop below; GCC 12 would not vectorise that loop).
      __m128d lane_min = _mm_set1_pd(kInfinity);
      for (; j + 2 <= m; j += 2) {
        const __m128d diag = _mm_loadu_pd(d1 + j - 1), skip = _mm_loadu_pd(d1 + j - 2);
        const __m128d v21 = _mm_add_pd(_mm_loadu_pd(d2 + j - 1), _mm_cvtps_pd(load2(cp + j)));
        __m128d best = diag, from = _mm_loadu_pd(s1 + j - 1);
        __m128d take = _mm_cmplt_pd(skip, best);
        from = select(take, _mm_loadu_pd(s1 + j - 2), from);
        best = select(take, skip, best);
        take = _mm_cmplt_pd(v21, best);
        from = select(take, _mm_loadu_pd(s2 + j - 1), from);
        best = select(take, v21, best);
        const __m128d value = _mm_add_pd(_mm_cvtps_pd(load2(c + j)), best);
        _mm_storeu_pd(d + j, value);
        _mm_storeu_pd(st + j, from);
        lane_min = _mm_min_pd(lane_min, value);
      }
      double lanes[2];
      _mm_storeu_pd(lanes, lane_min);
      row_min = std::min(row_min, std::min(lanes[0], lanes[1]));
#endif
      for (; j < m; ++j) {
        const double diag = d1[j - 1], skip = d1[j - 2], v21 = d2[j - 1] + static_cast<double>(cp[j]);
        double best = diag, from = s1[j - 1];
        if (skip < best) best = skip, from = s1[j - 2];
        if (v21 < best) best = v21, from = s2[j - 1];
        d[j] = static_cast<double>(c[j]) + best;
        st[j] = from;
        row_min = std::min(row_min, d[j]);
      }
    }
    ws.cells += m;
    // Every path has a prefix ending in row i or row i-1 (steps advance one
    // or two rows), and costs only grow along it.
    if (i >= 1 && std::min(row_min, prev_min) > thr) return false;
    prev_min = row_min;
    std::swap(ws.d2, ws.d1);
    std::swap(ws.d1, ws.d0);
    std::swap(ws.s2, ws.s1);
    std::swap(ws.s1, ws.s0);
    std::swap(ws.cost_prev, ws.cost);
  }
  pick_matches(ws.d1.data(), ws.s1.data(), m, thr, max_matches, ws.order, out, ws.out_sq);
  return !out.empty();
}

SubsequenceMatch subsequence_reference(SeqView q, SeqView s) {
  const uint32_t n = q.frames, m = s.frames, dims = q.dims;
  if (n == 0 || m == 0) return {0, 0, kInfinity};
  std::vector<double> d(static_cast<size_t>(n) * m, kInfinity);
  std::vector<uint32_t> from(static_cast<size_t>(n) * m, 0);
  const auto cost = [&](uint32_t i, uint32_t j) {
    return static_cast<double>(frame_sq_dist(q.data + static_cast<size_t>(i) * dims, s.data + static_cast<size_t>(j) * dims, dims));
  };
  for (uint32_t i = 0; i < n; ++i) {
    for (uint32_t j = 0; j < m; ++j) {
      const size_t at = static_cast<size_t>(i) * m + j;
      if (i == 0) {
        d[at] = cost(0, j);
        from[at] = j;
        continue;
      }
      double best = kInfinity;
      uint32_t begin = 0;
      const size_t up = at - m;  // (i-1, j)
      if (j >= 1 && d[up - 1] < best) best = d[up - 1], begin = from[up - 1];
      if (j >= 2 && d[up - 2] < best) best = d[up - 2], begin = from[up - 2];
      if (i == 1) {
        if (cost(0, j) < best) best = cost(0, j), begin = j;
      } else if (j >= 1 && d[up - m - 1] + cost(i - 1, j) < best) {
        best = d[up - m - 1] + cost(i - 1, j), begin = from[up - m - 1];
      }
      d[at] = cost(i, j) + best;
      from[at] = begin;
    }
  }
  SubsequenceMatch best{0, 0, kInfinity};
  for (uint32_t j = 0; j < m; ++j) {
    const size_t at = static_cast<size_t>(n - 1) * m + j;
    if (d[at] < best.distance) best = {from[at], j + 1, d[at]};
  }
  best.distance = std::sqrt(best.distance);
  return best;
}

std::vector<SubsequenceHit> subsequence_knn_scan(const SequenceSet& set, SeqView q, size_t k,
                                                 const SubsequenceOptions& sub, const ScanOptions& options,
                                                 ScanStats* stats) {
  const auto start = std::chrono::steady_clock::now();
  if (k == 0 || !usable(set, q, sub)) {
    if (stats != nullptr) *stats = ScanStats{};
    return {};
  }
  // Each worker keeps its k best (a max-heap by hit_less); the k-th distance
  // of any worker's full heap bounds the answer's (shared through `bound`).
  std::atomic<double> bound{kInfinity};
  const auto kth = [&](const Worker& w) {
    const double own = w.hits.size() == k ? w.hits.front().match.distance : kInfinity;
    return std::min(own, bound.load(std::memory_order_relaxed));
  };
  const auto accept = [&](Worker& w, const SubsequenceHit& h) {
    if (w.hits.size() == k && !hit_less(h, w.hits.front())) return;
    w.hits.push_back(h);
    std::push_heap(w.hits.begin(), w.hits.end(), hit_less);
    if (w.hits.size() > k) {
      std::pop_heap(w.hits.begin(), w.hits.end(), hit_less);
      w.hits.pop_back();
    }
    if (w.hits.size() == k) lower_to(bound, w.hits.front().match.distance);
  };
  size_t eligible = 0;
  std::vector<Worker> workers = visit(set, q, sub, options, &eligible, kth, accept);
  return finish(workers, eligible, k, start, stats);
}

std::vector<SubsequenceHit> subsequence_range_scan(const SequenceSet& set, SeqView q, double eps,
                                                   const SubsequenceOptions& sub, const ScanOptions& options,
                                                   ScanStats* stats) {
  const auto start = std::chrono::steady_clock::now();
  if (!(eps >= 0) || !usable(set, q, sub)) {
    if (stats != nullptr) *stats = ScanStats{};
    return {};
  }
  const auto limit = [&](const Worker&) { return eps; };
  const auto accept = [&](Worker& w, const SubsequenceHit& h) {
    if (h.match.distance <= eps) w.hits.push_back(h);
  };
  size_t eligible = 0;
  std::vector<Worker> workers = visit(set, q, sub, options, &eligible, limit, accept);
  return finish(workers, eligible, SIZE_MAX, start, stats);
}

}  // namespace mocapdb::distance
