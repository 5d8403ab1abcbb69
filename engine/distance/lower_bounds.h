// Exact lower bounds for DTW (squared form) and ERP. Internal.
//
// All DTW bounds here are in squared units (compare with dtw_squared) and
// hold for any pair of lengths under the band rule of distance.h.
#pragma once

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

// The frames LB_Kim reads of many sequences (0, 1, m-2, m-1, clamped for
// short ones), contiguous: a query bounds candidates from here without
// touching their scattered sequences (one cache line or two per entry).
struct EndpointTable {
  static constexpr uint32_t kSlots = 4;
  explicit EndpointTable(uint32_t dims_ = 1) : dims(dims_) {}
  uint32_t dims;
  std::vector<uint32_t> frames;  // per entry: its sequence's frame count, 0 = no sequence
  HugePageVector<float> values;  // per entry: kSlots x dims floats
  size_t size() const { return frames.size(); }
  // REQUIRES: s.dims == dims.
  void append(SeqView s);
  void append_missing();  // an entry without a sequence (bound: +inf)
};

// lb_kim_sq(a, b) for the entry's sequence b, bit for bit; +inf for a
// missing entry. REQUIRES: a.dims == table.dims, entry < table.size().
double lb_kim_sq(SeqView a, const EndpointTable& table, size_t entry);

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
