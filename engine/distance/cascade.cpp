#include "engine/distance/cascade.h"

#include <algorithm>
#include <cmath>

#include "engine/distance/dtw.h"
#include "engine/distance/lower_bounds.h"
#include "engine/distance/metric_distances.h"

namespace mocapdb::distance {

Cascade::Cascade(const SequenceSet& set, SeqView q, const DistanceParams& params,
                 BoundCascade bounds)
    : set_(set), q_(q), params_(params), bounds_(bounds) {
  // The ERP bound reads the set's sums with the query's dims: only when they
  // agree (every caller's case; otherwise no ERP bound, never a bad read).
  // DTW's ERP term uses the same bound for its part.
  if ((params.kind == DistanceKind::kErp || params.erp_factor() > 0) && q.dims == set.dims())
    q_summary_ = summarize(q, params);
  if (params.kind == DistanceKind::kDtw && bounds != BoundCascade::kNone) build_cover_tables();
}

double Cascade::erp_bound(size_t i) const {
  return q_summary_.frame_sum.size() == set_.dims() ? erp_lower_bound(q_summary_, set_.frame_sum(i), set_.norm_sum(i))
                                                    : 0.0;
}

double Cascade::endpoint_bound(const EndpointTable& table, size_t entry, size_t i) const {
  const double kim = std::sqrt(lb_kim_sq(q_, table, entry)) * (1 - 1e-6);
  const double factor = params_.erp_factor();
  return factor > 0 ? kim + factor * erp_bound(i) * (1.0 - 1e-12) : kim;
}

void Cascade::endpoint_bounds_block(const EndpointTable& table, size_t block, double* out) const {
  constexpr uint32_t kLanes = EndpointTable::kLanes;
  double kim[kLanes], erp[kLanes] = {};
  lb_kim_block_sq(q_, table, block, kim);
  const double factor = params_.erp_factor();
  // As erp_bound(i): 0 when the query has no sums of the set's dims (and
  // when the table has none).
  if (factor > 0 && q_summary_.frame_sum.size() == set_.dims() && table.has_sums())
    erp_sums_bound_block(q_summary_.frame_sum.data(), q_summary_.norm_sum, table, block, erp);
  for (uint32_t l = 0; l < kLanes; ++l) {
    const double bound = std::sqrt(kim[l]) * (1 - 1e-6);
    out[l] = factor > 0 ? bound + factor * erp[l] * (1.0 - 1e-12) : bound;
  }
}

void Cascade::build_cover_tables() {
  uint32_t longest = 0;
  for (size_t i = 0; i < set_.size(); ++i) longest = std::max(longest, set_.view(i).frames);
  cover_.assign(longest + 1, {});
  cover_radius_.assign(longest + 1, 0);
  for (size_t i = 0; i < set_.size(); ++i) {
    const uint32_t m = set_.view(i).frames;
    if (!cover_[m].empty()) continue;
    cover_radius_[m] = set_.envelope_radius(i);
    cover_[m].resize(q_.frames);
    covering_frames(q_.frames, m, cover_radius_[m], params_.band, cover_[m].data());
  }
}

const int32_t* Cascade::cover_for(uint32_t m, uint32_t radius) const {
  if (m >= cover_.size() || cover_[m].empty() || cover_radius_[m] != radius) return nullptr;
  return cover_[m].data();
}

void Cascade::prefetch(size_t i) const {
  const SeqView s = set_.view(i);
  __builtin_prefetch(s.data);
  __builtin_prefetch(s.frame(s.frames - 1));
  if (params_.kind == DistanceKind::kDtw && bounds_ != BoundCascade::kNone) {
    const size_t count = static_cast<size_t>(s.frames) * s.dims;
    const float *upper = set_.upper(i), *lower = set_.lower(i);
    for (size_t off = 0; off < count && off < 64; off += 16) {
      __builtin_prefetch(upper + off);
      __builtin_prefetch(lower + off);
    }
  }
}

double Cascade::lower_bound(size_t i, double threshold, Workspace& ws) const {
  const SeqView s = set_.view(i);
  switch (params_.kind) {
    case DistanceKind::kDtw: {
      if (bounds_ == BoundCascade::kNone) return 0.0;
      const double kim = bounds_ == BoundCascade::kKeogh ? 0.0 : lb_kim_sq(q_, s);
      if (kim > abandon_threshold_sq(threshold)) return std::sqrt(kim);
      const uint32_t radius = set_.envelope_radius(i);
      const int32_t* cover = cover_for(s.frames, radius);
      const double keogh =
          cover != nullptr
              ? lb_keogh_cover_sq(q_, cover, set_.upper(i), set_.lower(i), nullptr)
              : lb_keogh_sq(q_, s.frames, set_.upper(i), set_.lower(i), radius, params_.band, nullptr);
      return std::sqrt(std::max(kim, keogh)) + params_.erp_factor() * erp_bound(i) * (1.0 - 1e-12);
    }
    case DistanceKind::kErp: return erp_bound(i);
    case DistanceKind::kTwed:
      return twed_length_bound(q_.frames, s.frames, params_.twed_nu, params_.twed_lambda);
    case DistanceKind::kEuclidean: return 0.0;
  }
  return 0.0;
}

double Cascade::evaluate(size_t i, double threshold, Workspace& ws,
                         CascadeCounters& counters) const {
  const SeqView s = set_.view(i);
  double d = kInfinity;
  switch (params_.kind) {
    case DistanceKind::kDtw: return evaluate_dtw(i, threshold, ws, counters);
    case DistanceKind::kErp:
      if (threshold < kInfinity &&
          erp_bound(i) > threshold * (1.0 + kBoundSlack)) {
        ++counters.pruned;
        return kInfinity;
      }
      d = erp(q_, s, threshold, ws);
      break;
    case DistanceKind::kTwed:
      if (threshold < kInfinity &&
          twed_length_bound(q_.frames, s.frames, params_.twed_nu, params_.twed_lambda) >
              threshold * (1.0 + kBoundSlack)) {
        ++counters.pruned;
        return kInfinity;
      }
      d = twed(q_, s, params_.twed_nu, params_.twed_lambda, threshold, ws);
      break;
    case DistanceKind::kEuclidean:
      d = euclidean_resampled(q_, s, std::clamp(params_.euclidean_length, 2u, kMaxResampleLength),
                              threshold, ws);
      break;
  }
  if (std::isnan(d)) d = kInfinity;  // as compute(): only from rejected parameters
  ++counters.computed;
  if (d == kInfinity) ++counters.abandoned;
  return d;
}

// LB_Kim (unless kKeogh), LB_Keogh (its per-row terms become the suffix
// bound that lets the DTW abandon earlier), optionally LB_Improved, then the
// DTW itself.
double Cascade::evaluate_dtw(size_t i, double threshold, Workspace& ws,
                             CascadeCounters& counters) const {
  const SeqView s = set_.view(i);
  const float *upper = set_.upper(i), *lower = set_.lower(i);
  const uint32_t radius = set_.envelope_radius(i);
  // With an ERP term the DTW part must stay under the threshold less the
  // term's bound (shrunk by 1e-12, the threshold grown by kBoundSlack, so
  // rounding never prunes a clip the distance would keep).
  const double factor = params_.erp_factor();
  double dtw_threshold = threshold;
  if (factor > 0 && threshold < kInfinity) {
    dtw_threshold = threshold * (1.0 + kBoundSlack) - factor * erp_bound(i) * (1.0 - 1e-12);
    if (dtw_threshold < 0) {
      ++counters.pruned;
      return kInfinity;
    }
  }
  const double thr_sq = abandon_threshold_sq(dtw_threshold);
  const double* suffix = nullptr;
  if (thr_sq < kInfinity && bounds_ != BoundCascade::kNone) {
    if (bounds_ != BoundCascade::kKeogh && lb_kim_sq(q_, s) > thr_sq) {
      ++counters.pruned;
      return kInfinity;
    }
    if (ws.lb_suffix.size() < q_.frames + 1) ws.lb_suffix.resize(q_.frames + 1);
    double* rows = ws.lb_suffix.data();
    const int32_t* cover = cover_for(s.frames, radius);
    double keogh;
    if (bounds_ == BoundCascade::kKimKeoghImproved) {
      keogh = lb_improved_sq(q_, s, upper, lower, radius, params_.band, rows, ws);
    } else if (cover != nullptr) {
      keogh = lb_keogh_cover_sq(q_, cover, upper, lower, rows, thr_sq);
    } else {
      keogh = lb_keogh_sq(q_, s.frames, upper, lower, radius, params_.band, rows, thr_sq);
    }
    if (keogh > thr_sq) {
      ++counters.pruned;
      return kInfinity;
    }
    rows[q_.frames] = 0.0;
    for (uint32_t r = q_.frames; r-- > 0;) rows[r] += rows[r + 1];
    suffix = rows;
  }
  ++counters.computed;
  float* costs = nullptr;  // the ERP part reuses the DTW's costs
  const double sq = dtw_squared(q_, s, params_.band, thr_sq, suffix, ws, CostLayout::kRowMajor,
                                factor > 0 ? &costs : nullptr);
  double d = sq < kInfinity ? add_erp_term(q_, s, params_, std::sqrt(sq), threshold, ws, costs) : kInfinity;
  if (std::isnan(d)) d = kInfinity;  // as evaluate(): only from rejected parameters
  if (d == kInfinity) ++counters.abandoned;
  return d;
}

}  // namespace mocapdb::distance
