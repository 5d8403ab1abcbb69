// Slack calibration for non-metric distances (METHOD.md §3 (d)): measures, on
// the index's stored sample queries, how far the reference bounds overshoot
// the true distances of each query's true nearest neighbours, and returns the
// smallest additive slack that keeps `target_recall` of those neighbours.
#pragma once

#include <cstddef>
#include <cstdint>

#include "engine/index/dri.h"

namespace mocapdb::index {

struct SlackCalibrationOptions {
  size_t k = 10;            // neighbours per sample query whose survival is required
  size_t max_queries = 0;   // sample queries used (0: all whose clip is still indexed)
};

struct SlackCalibration {
  double slack = 0;            // absolute; put it in DriParams::slack / QueryOptions::slack
  double recall_at_zero = 1;   // fraction of the sampled neighbours slack 0 keeps
  double recall_at_slack = 1;  // fraction `slack` keeps (>= target_recall)
  uint64_t pairs = 0;          // (sample query, true neighbour) pairs measured
  uint64_t queries = 0;        // sample queries used
  uint64_t distance_calls = 0; // oracle calls made
};

// A neighbour s of sample query q survives every query path (range at any
// eps >= d(q,s), k-NN) when slack >= max(LB_all(q,s) - d(q,s), d(q,s) - UB_k(q)),
// where LB_all is the bound over all M references (it covers FAR/NEAR sets and
// M_s) and UB_k the k-th smallest upper bound (the k-NN radius tightening).
// Cost: one early-abandoning k-NN scan (N oracle calls) per sample query.
// Errors: InvalidArgument if target_recall is not in (0, 1] or k == 0;
// FailedPrecondition if no sample query's clip is indexed.
Result<SlackCalibration> calibrate_slack(const DriIndex& idx, const PairDistance& dist, double target_recall,
                                         const SlackCalibrationOptions& options = {});

}  // namespace mocapdb::index
