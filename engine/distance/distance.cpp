#include "engine/distance/distance.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "engine/distance/dtw.h"
#include "engine/distance/lower_bounds.h"
#include "engine/distance/metric_distances.h"

namespace mocapdb::distance {

std::string_view distance_name(DistanceKind kind) {
  switch (kind) {
    case DistanceKind::kDtw: return "dtw";
    case DistanceKind::kErp: return "erp";
    case DistanceKind::kTwed: return "twed";
    case DistanceKind::kEuclidean: return "euclidean";
  }
  return "unknown";
}

Result<DistanceKind> parse_distance_name(std::string_view name) {
  for (DistanceKind k : {DistanceKind::kDtw, DistanceKind::kErp, DistanceKind::kTwed,
                         DistanceKind::kEuclidean}) {
    if (name == distance_name(k)) return k;
  }
  return Status::InvalidArgument("unknown distance '" + std::string(name) +
                                 "' (expected dtw, erp, twed or euclidean)");
}

bool is_metric(DistanceKind kind) { return kind != DistanceKind::kDtw; }

Status check_sequence(SeqView seq) {
  if (seq.data == nullptr) return Status::InvalidArgument("sequence has no data");
  if (seq.frames == 0 || seq.frames > kMaxFrames) {
    return Status::InvalidArgument("sequence has " + std::to_string(seq.frames) +
                                   " frames (allowed 1.." + std::to_string(kMaxFrames) + ")");
  }
  if (seq.dims == 0 || seq.dims > kMaxDims) {
    return Status::InvalidArgument("sequence has " + std::to_string(seq.dims) +
                                   " dims (allowed 1.." + std::to_string(kMaxDims) + ")");
  }
  const size_t count = static_cast<size_t>(seq.frames) * seq.dims;
  for (size_t i = 0; i < count; ++i) {
    if (!std::isfinite(seq.data[i])) {
      return Status::InvalidArgument("non-finite value at frame " + std::to_string(i / seq.dims) +
                                     ", dim " + std::to_string(i % seq.dims));
    }
  }
  return Status::OK();
}

Status check_params(const DistanceParams& p) {
  if (!std::isfinite(p.band) || p.band < 0) {
    return Status::InvalidArgument("band must be a finite fraction >= 0");
  }
  if (!std::isfinite(p.twed_nu) || p.twed_nu <= 0) {
    return Status::InvalidArgument("twed_nu must be > 0 (TWED is a metric only then)");
  }
  if (!std::isfinite(p.twed_lambda) || p.twed_lambda < 0) {
    return Status::InvalidArgument("twed_lambda must be >= 0");
  }
  if (!std::isfinite(p.erp_weight) || p.erp_weight < 0 || !std::isfinite(p.erp_scale) || p.erp_scale < 0) {
    return Status::InvalidArgument("erp_weight and erp_scale must be finite and >= 0");
  }
  if (p.euclidean_length < 2 || p.euclidean_length > kMaxResampleLength) {
    return Status::InvalidArgument("euclidean_length must be in 2.." + std::to_string(kMaxResampleLength));
  }
  return Status::OK();
}

namespace {

// The ERP part of a summary: frame_sum[k] = sum over frames of dimension k,
// *norm_sum = sum of the frame norms; accumulated in double (sums: dims
// doubles of scratch).
void sums_into(SeqView seq, double* sums, float* frame_sum, float* norm_sum) {
  std::fill(sums, sums + seq.dims, 0.0);
  double norms = 0.0;
  for (uint32_t i = 0; i < seq.frames; ++i) {
    const float* f = seq.frame(i);
    double sq = 0.0;
    for (uint32_t k = 0; k < seq.dims; ++k) {
      sums[k] += f[k];
      sq += double{f[k]} * f[k];
    }
    norms += std::sqrt(sq);
  }
  for (uint32_t k = 0; k < seq.dims; ++k) frame_sum[k] = static_cast<float>(sums[k]);
  *norm_sum = static_cast<float>(norms);
}

void add_sums(SeqView seq, SeqSummary& s) {
  std::vector<double> sums(seq.dims);
  s.frame_sum.resize(seq.dims);
  sums_into(seq, sums.data(), s.frame_sum.data(), &s.norm_sum);
}

}  // namespace

uint32_t summarize_into(SeqView seq, const DistanceParams& params, float* upper, float* lower, float* frame_sum,
                        float* norm_sum, Workspace& ws) {
  const double radius = std::ceil(std::max(0.0, params.band) * (seq.frames - 1.0));
  const auto envelope_radius = static_cast<uint32_t>(std::clamp(radius, 1.0, double(kMaxFrames)));
  envelope(seq, envelope_radius, upper, lower, ws);
  if (ws.frame_sums.size() < seq.dims) ws.frame_sums.resize(seq.dims);
  sums_into(seq, ws.frame_sums.data(), frame_sum, norm_sum);
  return envelope_radius;
}

SeqSummary summarize(SeqView seq, const DistanceParams& params) {
  SeqSummary s;
  const size_t count = static_cast<size_t>(seq.frames) * seq.dims;
  s.upper.resize(count);
  s.lower.resize(count);
  s.frame_sum.resize(seq.dims);
  Workspace ws;
  s.envelope_radius = summarize_into(seq, params, s.upper.data(), s.lower.data(), s.frame_sum.data(), &s.norm_sum, ws);
  return s;
}

namespace {

// The shape part of the REQUIRES of compute(): cheap enough for every call,
// and what keeps a caller's mistake from reading out of bounds.
bool comparable(SeqView a, SeqView b) {
  return a.data != nullptr && b.data != nullptr && a.dims == b.dims && a.dims > 0 &&
         a.frames > 0 && b.frames > 0 && a.frames <= kMaxFrames && b.frames <= kMaxFrames;
}

}  // namespace

static double compute_kind(SeqView a, SeqView b, const DistanceParams& params, double abandon_above,
                    Workspace& ws) {
  switch (params.kind) {
    case DistanceKind::kDtw: {
      float* costs = nullptr;  // the ERP term's costs are the DTW's: kept, not recomputed
      const double sq = dtw_squared(a, b, params.band, abandon_threshold_sq(abandon_above), nullptr, ws,
                                    CostLayout::kRowMajor, params.erp_factor() > 0 ? &costs : nullptr);
      if (sq == kInfinity) return kInfinity;
      return add_erp_term(a, b, params, std::sqrt(sq), abandon_above, ws, costs);
    }
    case DistanceKind::kErp: return erp(a, b, abandon_above, ws);
    case DistanceKind::kTwed:
      return twed(a, b, params.twed_nu, params.twed_lambda, abandon_above, ws);
    case DistanceKind::kEuclidean:
      return euclidean_resampled(a, b, std::clamp(params.euclidean_length, 2u, kMaxResampleLength),
                                 abandon_above, ws);
  }
  return kInfinity;
}

double compute(SeqView a, SeqView b, const DistanceParams& params, double abandon_above,
               Workspace& ws) {
  if (!comparable(a, b)) return kInfinity;
  const double d = compute_kind(a, b, params, abandon_above, ws);
  return std::isnan(d) ? kInfinity : d;  // NaN only from parameters check_params rejects
}

// The public bound is shrunk by 1e-12 relative so double rounding of the
// bound's sum (fewer, differently ordered terms than the path sum) can
// never put it above the distance.
double lower_bound(SeqView a, SeqView b, const SeqSummary& b_summary,
                   const DistanceParams& params, double abandon_above) {
  constexpr double kShrink = 1.0 - 1e-12;
  if (!comparable(a, b) || b_summary.upper.size() != size_t{b.frames} * b.dims ||
      b_summary.lower.size() != b_summary.upper.size() || b_summary.frame_sum.size() != b.dims) {
    return 0.0;
  }
  switch (params.kind) {
    case DistanceKind::kDtw: {
      const double kim = lb_kim_sq(a, b);
      if (kim > abandon_threshold_sq(abandon_above)) return std::sqrt(kim) * kShrink;
      const double keogh = lb_keogh_sq(a, b.frames, b_summary.upper.data(), b_summary.lower.data(),
                                       b_summary.envelope_radius, params.band, nullptr);
      double erp_term = 0.0;
      if (params.erp_factor() > 0) {  // banded ERP >= ERP >= its bound
        SeqSummary a_summary;
        add_sums(a, a_summary);
        erp_term = params.erp_factor() * erp_lower_bound(a_summary, b_summary);
      }
      return (std::sqrt(std::max(kim, keogh)) + erp_term) * kShrink;
    }
    case DistanceKind::kErp: {
      SeqSummary a_summary;
      add_sums(a, a_summary);
      return erp_lower_bound(a_summary, b_summary) * kShrink;
    }
    case DistanceKind::kTwed:
      return twed_length_bound(a.frames, b.frames, params.twed_nu, params.twed_lambda) * kShrink;
    case DistanceKind::kEuclidean: return 0.0;
  }
  return 0.0;
}

}  // namespace mocapdb::distance
