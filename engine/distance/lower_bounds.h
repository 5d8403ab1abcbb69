// Exact lower bounds for DTW (squared form) and ERP. Internal.
//
// All DTW bounds here are in squared units (compare with dtw_squared) and
// hold for any pair of lengths under the band rule of distance.h.
#pragma once

#include <algorithm>
#include <vector>

#include "engine/core/huge_page_allocator.h"
#include "engine/distance/distance.h"

namespace mocapdb::distance {

// Max/min envelope of `s` per dimension over the fixed window
// [k - radius, k + radius] (clipped), for every frame k.
// REQUIRES: upper/lower hold s.frames*s.dims floats each and overlap
// neither each other, nor s, nor ws's buffers.
void envelope(SeqView s, uint32_t radius, float* upper, float* lower, Workspace& ws);

// LB_Kim-style endpoint bound: the first and last cells are on every path;
// for sequences of >= 4 frames the cheapest second and second-to-last cells
// are added too.
double lb_kim_sq(SeqView a, SeqView b);

// LB_Kim's sum from its cell costs c(i, j) (doubles; i a frame of the
// n-frame query, j of the m-frame sequence, each among its first two and
// last two frames): the one rule every form of the bound uses.
template <typename Cost>
double lb_kim_from_costs(uint32_t n, uint32_t m, Cost c) {
  if (n == 1 && m == 1) return c(0, 0);
  double lb = c(0, 0) + c(n - 1, m - 1);
  if (n >= 4 && m >= 4) {
    lb += std::min({c(1, 0), c(0, 1), c(1, 1)});
    lb += std::min({c(n - 2, m - 1), c(n - 1, m - 2), c(n - 2, m - 2)});
  }
  return lb;
}

// The frames LB_Kim reads of many sequences (0, 1, m-2, m-1, clamped for
// short ones), contiguous: a query bounds candidates from here without
// touching their scattered sequences. Entries are stored in blocks of
// kLanes, value-major inside a block (value k of slot s of the block's
// entries side by side), so that lb_kim_block_sq works on kLanes entries
// per vector operation. With sums (append's second form), the table also
// holds each entry's ERP frame sums the same way and its norm sum, for the
// ERP term's bound of a whole block (erp_sums_bound_block). Lanes past the
// last entry hold zeros. Implemented in endpoint_table.cpp.
struct EndpointTable {
  static constexpr uint32_t kSlots = 4;
  static constexpr uint32_t kLanes = 8;
  // with_sums: entries carry ERP sums (append's second form).
  explicit EndpointTable(uint32_t dims_ = 1, bool with_sums = false) : dims(dims_), with_sums_(with_sums) {}
  uint32_t dims;
  std::vector<uint32_t> frames;  // per entry: its sequence's frame count, 0 = no sequence
  HugePageVector<float> values;  // per block: kSlots x dims x kLanes floats
  HugePageVector<float> sums;    // with sums, per block: dims x kLanes floats
  std::vector<float> norms;      // with sums, per entry
  size_t size() const { return frames.size(); }
  size_t blocks() const { return (frames.size() + kLanes - 1) / kLanes; }
  bool has_sums() const { return with_sums_; }
  // Value k of slot `slot` (frame 0, 1, m-2 or m-1) of `entry`.
  float value(size_t entry, uint32_t slot, uint32_t k) const {
    return values[((entry / kLanes * kSlots + slot) * dims + k) * kLanes + entry % kLanes];
  }
  // REQUIRES: s.dims == dims; the first form in a table without sums, the
  // second (frame_sum holds dims floats) in one with.
  void append(SeqView s);
  void append(SeqView s, const float* frame_sum, float norm_sum);
  void append_missing();  // an entry without a sequence (bound: +inf)

 private:
  bool with_sums_;
  void start_entry();  // room for one more entry (a new zeroed block when needed)
  void put_frames(SeqView s);
};

// lb_kim_sq(a, b) for the entry's sequence b, bit for bit; +inf for a
// missing entry. REQUIRES: a.dims == table.dims, entry < table.size().
double lb_kim_sq(SeqView a, const EndpointTable& table, size_t entry);
// out[l] = lb_kim_sq(a, table, block * kLanes + l) for the block's entries,
// bit for bit (+inf past the last entry): the same float sums, kLanes
// entries per vector operation. REQUIRES: a.dims == table.dims, block <
// table.blocks(), out holds kLanes doubles.
void lb_kim_block_sq(SeqView a, const EndpointTable& table, size_t block, double* out);
// out[l] = erp_lower_bound of summary `a` (its dims frame sums and norm sum)
// and entry block * kLanes + l, bit for bit with the entry's sums as the
// set held them (0 past the last entry). REQUIRES: table.has_sums(),
// a_sum holds table.dims floats, out holds kLanes doubles.
void erp_sums_bound_block(const float* a_sum, float a_norm, const EndpointTable& table, size_t block, double* out);

// Multivariate LB_Keogh of the rows of `x` against `y`'s envelope (built with
// radius `y_radius`; upper/lower as in SeqSummary), with the band windows of
// Band(x.frames, y_frames, band). A row whose window is wider than the
// envelope contributes 0 (still a bound). When per_row is non-null it
// receives each row's contribution (x.frames doubles). Stops early (returning
// the partial sum, still a bound) once the sum exceeds stop_above; per_row
// is then incomplete.
double lb_keogh_sq(SeqView x, uint32_t y_frames, const float* y_upper, const float* y_lower,
                   uint32_t y_radius, double band, double* per_row,
                   double stop_above = kInfinity);

// The envelope frame LB_Keogh uses for each of n rows against a sequence of
// m frames whose envelope has `radius` (-1: the row's window is wider than
// the envelope, the row contributes 0). out holds n entries. Depends only on
// (n, m, radius, band), so a scan computes it once per candidate length.
void covering_frames(uint32_t n, uint32_t m, uint32_t radius, double band, int32_t* out);
// lb_keogh_sq with the covering frames precomputed; the same value bit for bit.
double lb_keogh_cover_sq(SeqView x, const int32_t* cover, const float* y_upper, const float* y_lower,
                         double* per_row, double stop_above = kInfinity);

// LB_Improved (Lemire 2009) second pass: given a's rows projected onto b's
// envelope (as lb_keogh_sq does), adds LB_Keogh of b against the envelope of
// that projection. Returns LB_Keogh(a, env b) + second term; fills per_row
// like lb_keogh_sq for the first term only.
double lb_improved_sq(SeqView a, SeqView b, const SeqSummary& b_summary, double band,
                      double* per_row, Workspace& ws);
// The same with b's envelope given directly (e.g. from a SequenceSet).
double lb_improved_sq(SeqView a, SeqView b, const float* b_upper, const float* b_lower, uint32_t b_radius,
                      double band, double* per_row, Workspace& ws);

// ERP bound from summaries: max(||sum(a) - sum(b)||, |norms(a) - norms(b)|),
// less a slack covering float rounding of the stored sums.
double erp_lower_bound(const SeqSummary& a, const SeqSummary& b);
// The same with b's sums given directly (b_frame_sum: a.frame_sum.size()
// floats, e.g. from a SequenceSet).
double erp_lower_bound(const SeqSummary& a, const float* b_frame_sum, float b_norm_sum);

}  // namespace mocapdb::distance
