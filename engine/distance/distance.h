// Elastic distances between embedded clips: DTW (with exact lower bounds),
// ERP and TWED (true metrics), and Euclidean on resampled sequences.
//
// A sequence is T frames x d dims of float32, row-major (the d values of a
// frame are contiguous). All functions here work on borrowed views and never
// touch storage.
//
// Thread-safety: every function is thread-compatible. compute() and the
// scans need one Workspace per thread; summaries and views may be shared by
// readers freely.
//
// DTW band rule (exact, symmetric, valid for unequal lengths). For a of n
// frames and b of m frames let p = n-1, q = m-1. Cell (i, j) lies in the band
// iff
//     2 * |i*q - j*p| <= R2,   R2 = max(floor(2 * band * p * q), max(p, q)).
// In words: frame i of a may match frame j of b when their normalised times
// i/p and j/q differ by at most `band`; the floor max(p, q) keeps at least
// the digital diagonal from (0,0) to (n-1, m-1) inside the band, so every
// pair of lengths has a finite distance. For n == m this is |i-j| <= floor(band*p)
// (band 0 is the Euclidean diagonal, band >= 1 is unconstrained DTW). The rule
// depends on the lengths only through normalised time, which is why a stored
// clip's envelope (radius ceil(band*q)) bounds queries of any length.
#pragma once

#include <cstdint>
#include <limits>
#include <string_view>
#include <vector>

#include "mocapdb/status.h"

namespace mocapdb::distance {

// A borrowed sequence: `frames` rows of `dims` floats. The caller keeps
// `data` alive while the view is used.
struct SeqView {
  const float* data = nullptr;
  uint32_t frames = 0;
  uint32_t dims = 0;
  const float* frame(uint32_t i) const { return data + static_cast<size_t>(i) * dims; }
};

// Sequences longer than this are refused (checked_add, check_sequence): it
// bounds memory and keeps the band arithmetic inside 64-bit integers.
inline constexpr uint32_t kMaxFrames = 1u << 20;
inline constexpr uint32_t kMaxDims = 1024;
inline constexpr uint32_t kMaxResampleLength = 4096;

// Returns InvalidArgument unless 1 <= frames <= kMaxFrames, 1 <= dims <=
// kMaxDims, data != nullptr, and every value is finite.
Status check_sequence(SeqView seq);

enum class DistanceKind : uint8_t { kDtw, kErp, kTwed, kEuclidean };

// "dtw", "erp", "twed", "euclidean".
std::string_view distance_name(DistanceKind kind);
// Inverse of distance_name; InvalidArgument names the unknown string.
Result<DistanceKind> parse_distance_name(std::string_view name);
// True for the kinds that satisfy the triangle inequality (ERP, TWED, Euclidean).
bool is_metric(DistanceKind kind);

struct DistanceParams {
  DistanceKind kind = DistanceKind::kDtw;
  // DTW Sakoe-Chiba band as a fraction of normalised time (rule above).
  // 0 = diagonal only, >= 1 = unconstrained. ERP/TWED are never banded: a
  // band breaks their triangle inequality.
  double band = 0.1;
  // TWED stiffness (per frame of time difference) and deletion penalty.
  // TWED is a metric for twed_nu > 0 and twed_lambda >= 0.
  double twed_nu = 0.001, twed_lambda = 1.0;
  // kEuclidean resamples both sequences to this many frames
  // (2..kMaxResampleLength; compute() clamps values outside).
  uint32_t euclidean_length = 32;
  // DTW only: the distance becomes DTW + erp_weight * erp_scale * ERP, the
  // ERP restricted to the same band (erp_banded, metric_distances.h).
  // erp_scale puts ERP (a sum of frame distances) on DTW's footing (the
  // root of a sum of squares); a database measures it once per index
  // (erp_scale_for). 0 = plain DTW. Every DTW lower bound stays a bound
  // (the ERP term is >= 0).
  double erp_weight = 0.0, erp_scale = 0.0;
  double erp_factor() const { return kind == DistanceKind::kDtw ? erp_weight * erp_scale : 0.0; }
};

// Returns InvalidArgument for a negative or non-finite band, erp_weight or
// erp_scale, twed_nu <= 0,
// twed_lambda < 0, or euclidean_length outside 2..kMaxResampleLength.
// Parameters read from storage should pass through here first; compute()
// never crashes on bad ones (NaN band = 0, length clamped) but their
// distances are meaningless.
Status check_params(const DistanceParams& params);

// Per-sequence precomputation stored with each clip. All fields are plain
// float arrays (plus one radius) so storage can serialise them as they are.
struct SeqSummary {
  // LB_Keogh envelope: upper/lower[k*dims + c] = max/min of dimension c over
  // frames [k - envelope_radius, k + envelope_radius] (clipped). frames*dims each.
  std::vector<float> upper, lower;
  uint32_t envelope_radius = 0;
  // Sum of all frames, per dimension (dims floats): ERP's lower bound.
  std::vector<float> frame_sum;
  // Sum of the frame norms ||x_t|| (the ERP distance to the empty sequence).
  float norm_sum = 0;
};

// REQUIRES: check_sequence(seq).ok(). The envelope radius is
// max(1, ceil(params.band * (frames - 1))); bounds stay valid (only looser)
// when the summary was built with a different band than the query uses.
SeqSummary summarize(SeqView seq, const DistanceParams& params);

class Workspace;
// summarize() into caller memory: the envelope into upper and lower
// (seq.frames x seq.dims floats each), the ERP sums into frame_sum
// (seq.dims floats) and *norm_sum; returns the envelope radius. The values
// are summarize()'s, bit for bit; nothing is allocated once ws has grown to
// seq's size (what a load of many sequences needs).
// REQUIRES: check_sequence(seq).ok(); the outputs overlap neither each
// other, nor seq, nor ws's buffers.
uint32_t summarize_into(SeqView seq, const DistanceParams& params, float* upper, float* lower, float* frame_sum,
                        float* norm_sum, Workspace& ws);

// Scratch memory for one thread. Buffers grow on first use to the largest
// sequence seen (band_costs: the largest pair's band, at most
// max_kept_costs floats) and are then reused: the DP loops never allocate.
class Workspace {
 public:
  Workspace() = default;
  // Cells evaluated by all compute() calls on this workspace so far
  // (one DP cell, or one resampled frame for kEuclidean).
  uint64_t cells() const { return cells_; }
  void reset_cells() { cells_ = 0; }

  // Internal: used by the kernels in this folder.
  std::vector<double> row_prev, row_cur;
  std::vector<float> cost_row;
  std::vector<float> transposed;     // b as dims x frames (SoA) for the DTW cost pass
  std::vector<double> lb_suffix;      // cumulative per-row lower bound (DTW)
  std::vector<float> resample_a, resample_b;
  std::vector<float> frame_norms, dist_prev, dist_cur;  // ERP / TWED rows
  std::vector<float> frame_norms_a, zero_frame;        // ERP: a's frame norms; dims zeros (never written)
  std::vector<float> band_costs;  // every band cell's squared cost, row by row (dtw_squared's kept_costs)
  // A pair with more band cells than this keeps no costs (its ERP term
  // computes its own): 2^22 floats, 16 MiB per workspace at most.
  size_t max_kept_costs = size_t{1} << 22;
  std::vector<float> projection, proj_upper, proj_lower;
  std::vector<float> suffix_max, suffix_min, prefix_max, prefix_min;  // envelope()
  std::vector<double> frame_sums;                                    // summarize_into()
  uint64_t cells_ = 0;
};

inline constexpr double kInfinity = std::numeric_limits<double>::infinity();

// The distance between a and b under params.kind. Returns +inf as soon as the
// distance provably exceeds `abandon_above`; every finite value returned is
// exact and independent of `abandon_above` (bit for bit). DTW is the square
// root of the squared-Euclidean path sum; ERP, TWED and Euclidean use the
// Euclidean frame norm.
// REQUIRES: a.dims == b.dims, both pass check_sequence, params pass check_params.
// A shape violation (dims differ, no frames, > kMaxFrames, null data)
// returns +inf rather than reading out of bounds; non-finite values are
// not checked here (check_sequence does that once, at insert).
// Symmetric up to rounding (compute(a,b) and compute(b,a) may differ in the
// last bits); scans always pass the query as `a`.
double compute(SeqView a, SeqView b, const DistanceParams& params, double abandon_above,
               Workspace& ws);

// A cheap exact lower bound on compute(a, b): DTW uses LB_Kim (endpoints)
// then, unless that already exceeds `abandon_above`, multivariate LB_Keogh of
// a against b's envelope. ERP uses max(||sum(a) - sum(b)||, |sum ||a_t|| -
// sum ||b_t|| |). TWED uses |n - m| * (nu + lambda) (the deletions any
// alignment needs). Euclidean returns 0. Never exceeds compute(a, b, params, inf).
// REQUIRES: b_summary == summarize(b, any params); as for compute(). Returns
// 0 (a valid, useless bound) when shapes or summary sizes do not match.
double lower_bound(SeqView a, SeqView b, const SeqSummary& b_summary,
                   const DistanceParams& params, double abandon_above);

}  // namespace mocapdb::distance
