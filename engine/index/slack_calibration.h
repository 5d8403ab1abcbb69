// Slack calibration for non-metric distances (METHOD.md §3 (d)): measures, on
// a seeded sample of indexed clips used as queries (their stored reference
// distances are their query distances), how far the reference bounds
// overshoot the true distances of each query's true nearest neighbours, and
// returns the smallest relative slack (engine/index/bounds.h) that keeps
// `target_recall` of those neighbours with a margin for sampling: the sample
// may miss at most (1 - target) pairs - 2 sqrt(pairs target (1 - target))
// (two binomial standard deviations fewer than the target allows).
#pragma once

#include <cstddef>
#include <cstdint>

#include "engine/index/dri.h"

namespace mocapdb::index {

struct SlackCalibrationOptions {
  size_t k = 10;            // neighbours per sample query whose survival is required
  size_t max_queries = 256; // clips used as queries (fewer when the index has fewer); 0 = every clip
  // Each query is measured twice: as is, and as if its far_skip nearest
  // clips were not there (at most half the others) — the query of a
  // condition the database lacks (another style or performer, measured:
  // eval --across style) or under a tag filter, whose neighbours lie
  // farther, where DTW's bounds overshoot more. 0 = the plain query only.
  size_t far_skip = 100;
  uint64_t seed = 1;
};

struct SlackCalibration {
  double slack = 0;            // relative, [0, 1); put it in DriParams::slack / QueryOptions::slack
  double recall_at_zero = 1;   // fraction of the sampled neighbours slack 0 keeps
  double recall_at_slack = 1;  // fraction `slack` keeps (>= target_recall)
  uint64_t pairs = 0;          // (sample query, true neighbour) pairs measured
  uint64_t queries = 0;        // clips used as queries
  uint64_t distance_calls = 0; // oracle calls made
};

// A neighbour s of query q survives every query path (range at any
// eps >= d(q,s), k-NN) when, with a = d(q,r_j), b = d(r_j,s),
//   slack >= max_j (|a - b| - d(q,s)) / max(a, b)   (no reference bound excludes it;
//                                                     covers FAR/NEAR and M_s)
//   slack >= 1 - U_r / d(q,s)                        (the k-NN radius tightening
//                                                     by the k-th smallest upper bound,
//                                                     for every k >= r, the rank of s;
//                                                     U_r that of slack 0, over the
//                                                     eligible clips: in the far
//                                                     measurement neither the skipped
//                                                     clips' ranks nor their bounds count).
// So the slack holds for k-NN queries of any k <= options.k. Reference clips
// are not used as queries (their own reference makes their bounds exact).
// recall_at_slack is below the target only when the slack hits its cap 0.999.
// Both measurements' pairs form one sample (the target holds over both; on
// an index of fewer than 2k + 1 clips a rank may count in both, under its
// two radii). Cost: one early-abandoning (k + skip)-NN scan (N oracle calls)
// per query, skip = min(far_skip, (N - 1) / 2).
// Errors: InvalidArgument if target_recall is not in (0, 1] or k == 0;
// FailedPrecondition if the index has fewer than 2 clips.
Result<SlackCalibration> calibrate_slack(const DriIndex& idx, const PairDistance& dist, double target_recall,
                                         const SlackCalibrationOptions& options = {});

}  // namespace mocapdb::index
