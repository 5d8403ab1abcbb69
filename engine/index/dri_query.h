// Queries over a DriIndex (METHOD.md §4): range and k-NN through both
// directions of the index, the one-way reference baseline (LAESA/Omni: bounds
// over all M references, no FAR/NEAR sets) and the exact scans that check them.
//
// Contract shared by every query:
// - `query_ref_dist[j]` = d(q, r_j) for every reference j of the index,
//   computed by the caller with the same distance as `dist` (M calls;
//   reference_distances in the stats). It is also used as an exact distance
//   to the reference clips to seed the k-NN radius.
// - Answers are sorted by (score, clip id); k-NN keeps the k smallest
//   (score, clip id) pairs, so ties are broken by clip id. score = distance,
//   except in a k-NN with hub reduction (QueryOptions::hub_weight w != 0):
//   score = hub_score(distance, w * hub_radius(clip), w), still exact (the
//   bounds go through hub_score, each distance abandons at hub_abandon_at
//   of its clip's offset, the FAR/NEAR sets at that of the largest offset;
//   engine/distance/hub_score.h).
// - With a metric distance and slack 0 every answer equals the exact scan's
//   exactly (same ids, same distances). Slack s in [0, 1) loosens every
//   bound (also the FAR/NEAR set test) to the relaxed triangle inequality
//   d(x,z) <= (d(x,y) + d(y,z)) / (1 - s) (engine/index/bounds.h).
// - Queries only read the index; several may run at once on one index.
// Errors: InvalidArgument for a query_ref_dist of the wrong size or with
// NaN/inf/negative values, a negative or NaN eps, or a slack outside [0, 1).
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <span>
#include <vector>

#include "engine/core/huge_page_allocator.h"
#include "engine/index/dri.h"

namespace mocapdb::index {

struct QueryStats {
  uint64_t clips = 0;                    // indexed clips
  uint64_t reference_distances = 0;      // d(q, r_j) the caller computed (M)
  uint64_t dropped_by_sets = 0;          // removed by FAR/NEAR set algebra, never looked at
  uint64_t dropped_by_lower_bound = 0;   // LB > eps (or > the k-NN radius), slack included
  uint64_t accepted_by_upper_bound = 0;  // UB <= eps (range queries), slack included
  uint64_t distances_computed = 0;       // oracle calls made by the query
  uint64_t distances_abandoned = 0;      // of those, returned +inf
  uint64_t row_order_candidates = 0;     // k-NN: candidates left to a row-order visit (QueryOptions)
  // Evidence that the slack's relaxed bounds did not hold for this query:
  // eligible reference clips (their distances are known exactly) that
  // belong among the answers (within eps; nearer than the k-th answer, or
  // any when there are fewer than k) but are missing from them — each was
  // pruned by a bound that was not one (a metric, slack 0: always 0) —
  // and the largest slack the lower bounds of the kAnswersChecked nearest
  // answers needed: max over them s and references j of (|a - b| - m (a + b)
  // - d(q,s)) / max(a, b), a = d(q,r_j), b = d(r_j,s), m = kRoundingMargin
  // (bounds.h); above the slack used when a bound overshot an answer.
  uint64_t references_missed = 0;
  double answer_slack_needed = 0;
  // k-NN: answers fewer than min(k, eligible clips) (bounds that did not
  // hold pruned or abandoned clips the answer needed; 0 for a metric).
  uint64_t answers_short = 0;
  double seconds = 0;
};

// The answers check_answers measures answer_slack_needed on: the
// calibration's neighbours per query (SlackCalibrationOptions::k).
inline constexpr size_t kAnswersChecked = 10;

// True when a query's check (the stats of an index query) says its answers
// cannot be trusted at `slack`: a reference clip missed, or the nearest
// answers needed more than kAnswerCheckSlackShare of the slack (they are a
// sample of the neighbours: bounds that came within a tenth of failing on
// them failed on others; docs/INDEX.md, session 16).
inline constexpr double kAnswerCheckSlackShare = 0.9;
inline bool answer_check_failed(const QueryStats& st, double slack) {
  return st.references_missed > 0 || st.answers_short > 0 || st.answer_slack_needed > kAnswerCheckSlackShare * slack;
}

struct Hit {
  ClipId clip = kNoClip;
  double distance = 0;   // exact, or the upper bound when by_upper_bound and not recomputed
  bool by_upper_bound = false;
  double score = 0;      // the ranking key (see the top): distance unless hub reduction
};

// Every row's reference distances, column-major, for the queries' bounds:
// column j holds d(r_j, rows[i].clip) for all rows i contiguously, so the
// bounds over all M references of a block of rows are elementwise float
// operations the compiler vectorises (the rows' own vectors are one heap
// block per clip, read row by row). A derived, query-side copy of
// DriIndex::rows: make it once per loaded index (make_ref_columns, O(N M)),
// and pass it with every query on that same, unchanged index.
struct RefColumns {
  static constexpr size_t kBlock = 64;  // rows per bound block (= a SetPruner bitmap word)
  size_t rows = 0, refs = 0;
  size_t stride = 0;                    // rows rounded up to kBlock; padding holds 0
  std::vector<ClipId> ids;              // ids[i] = rows[i].clip
  HugePageVector<float> dist;           // refs x stride
  std::vector<float> hub;               // hub[i] = hub_radius(idx, rows[i]), size rows
  float hub_max = 0;                    // max of hub (0 when empty)
};
RefColumns make_ref_columns(const DriIndex& idx);

struct QueryOptions {
  // Range queries: compute the exact distance of UB-accepted hits (and drop
  // them if a non-metric distance exceeds eps). k-NN always computes them.
  bool exact_distance_for_upper_bound_hits = true;
  double slack = -1;                    // < 0: the index's params.slack
  std::function<bool(ClipId)> filter;   // optional: only clips it accepts are answers
  ClipId exclude = kNoClip;             // never an answer (e.g. the query clip itself)
  // Optional: make_ref_columns(idx) of this very index (not owned; must
  // outlive the query). Without it each query builds a temporary copy.
  // A copy whose sizes disagree with the index is an InvalidArgument.
  const RefColumns* columns = nullptr;
  // Optional hint (k-NN): before each distance, called for the candidates
  // kPrefetchAhead * (3 - stage) places later in the visit with stage 0, 1
  // and 2 (far to near), so the caller can load what it needs in dependent
  // steps (bookkeeping, then headers, then data). Never called with kNoClip.
  static constexpr size_t kPrefetchAhead = 4;
  std::function<void(ClipId clip, int stage)> prefetch;
  // Optional: an exact lower bound on the distance to rows[row].clip that
  // costs less than the distance (e.g. LB_Kim from a compact table), taken
  // with the reference bounds before any distance — k-NN: for every
  // candidate, whose visit it also orders; range: for every candidate whose
  // distance would be computed. No slack is applied to it.
  std::function<double(size_t row)> row_lower_bound;
  // Optional, k-NN: row_lower_bound of rows [first, first + kRowBoundBlock)
  // at once into out (for rows past the last, anything), bit for bit; used
  // instead of it for the candidates of a block (a vector kernel over the
  // compact table). first is a multiple of kRowBoundBlock.
  static constexpr size_t kRowBoundBlock = 8;
  std::function<void(size_t first, double* out)> row_lower_bounds_block;
  // Optional: evaluates several candidates at once (e.g. on several cores):
  // out[i] = dist(clips[i], abandon_above) for every i, in any order or
  // concurrently. Without it each distance is computed in turn. k-NN visits
  // its candidates in rounds of kRound (row_order_round in row order)
  // whether or not this is given: a round is fixed before any of its
  // distances, and hits are taken in visit order, so the answers are the
  // same with it, without it and for any number of threads behind it (a distance abandoned at a looser radius changes only
  // how a rejection is counted: abandoned, or pruned by the caller's
  // bounds). k-NN evaluates its first two rounds in turn (most queries end
  // there), then hands over each round that batch_min_seconds lets go;
  // range queries, whose radius is
  // fixed, hand it all their pending distances at once (a single one is
  // computed in turn).
  static constexpr size_t kRound = 16;
  // k-NN only: hub reduction, rank by hub_score(d, hub_weight *
  // hub_radius(clip), hub_weight); in [0, 1), 0 = plain distance. Range
  // queries ignore it.
  double hub_weight = 0;
  std::function<void(std::span<const ClipId> clips, double abandon_above, std::span<double> out)> distance_batch;
  // Optional: runs fn(part) once for every part in [0, parts), in any
  // order or concurrently (e.g. on the query's cores), returning when all
  // are done. Indexes of at least kParallelRows rows split the bounds over
  // all rows (k-NN and range) and k-NN's row_lower_bound pass into parts
  // with it; each part keeps its own candidates, joined in part order, so
  // the answers and the counts are the same with it and without it.
  // row_lower_bound and filter must then be callable concurrently.
  static constexpr size_t kParallelRows = 8192;
  std::function<void(size_t parts, const std::function<void(size_t part)>& fn)> parallel_for;
  // k-NN only: a visit that has gone through row_order_after candidates in
  // bound order and still has more than row_order_min within the radius
  // visits the rest in row order (the order the caller stores the clips
  // in, so their data is read in sequence, not scattered), each still
  // skipped when its lower bound exceeds the radius of its round. The radius
  // is near its final value by then; for a metric (no slack) the answers are
  // the same in either order, with slack a candidate whose bound is not a
  // true bound may be examined at another radius. Deterministic (the same
  // for any thread count). row_order_after = SIZE_MAX: bound order only.
  size_t row_order_after = 256;
  size_t row_order_min = 2048;
  // Rounds in row order hold up to row_order_round candidates (kRound
  // before): a round is the unit handed to distance_batch, and at kRound a
  // handover cost the workers' wake-up on every 16 candidates (50 000 clips,
  // 2 cores: p95 18.7-18.9 -> 15.9-16.2 ms, docs/INDEX.md session 17). A
  // constant, so the answers do not depend on the thread count.
  size_t row_order_round = 1024;
  // k-NN only: a round goes to distance_batch only when it is expected to
  // take at least this long in turn (its size x the mean time per distance
  // of the rounds evaluated in turn so far, measured with a steady clock):
  // a short round costs more to hand over (the helpers' wake-up, the round's
  // looser abandoning, the prefetching an in-turn round does) than the other
  // cores give back. 0: every round of more than one candidate after the
  // first two goes. The answers and distances_computed do not depend on it;
  // distances_abandoned (and how the caller's own bounds count rejections)
  // may, now also with the machine's timing.
  double batch_min_seconds = 0;
};

// §4 steps 1-4: all clips with d(q, s) <= eps.
Result<std::vector<Hit>> range_query(const DriIndex& idx, std::span<const float> query_ref_dist, double eps,
                                     const QueryDistance& dist, const QueryOptions& options, QueryStats* stats);

// k nearest: best-first by lower bound with a shrinking radius; the FAR/NEAR
// sets are applied at the starting radius and again at the one the
// candidates' upper bounds tighten it to when there are more than k
// candidates (each candidate's lower bound over all M references drops the
// rest). Fewer than k when fewer eligible clips, or (under slack, bounds
// that did not hold) short: QueryStats::answers_short says so and fails the
// answer check.
Result<std::vector<Hit>> knn_query(const DriIndex& idx, std::span<const float> query_ref_dist, size_t k,
                                   const QueryDistance& dist, const QueryOptions& options, QueryStats* stats);

// The one-way reference index baseline over the same references.
Result<std::vector<Hit>> range_query_one_way(const DriIndex& idx, std::span<const float> query_ref_dist, double eps,
                                             const QueryDistance& dist, const QueryOptions& options, QueryStats* stats);
Result<std::vector<Hit>> knn_query_one_way(const DriIndex& idx, std::span<const float> query_ref_dist, size_t k,
                                           const QueryDistance& dist, const QueryOptions& options, QueryStats* stats);

// Exact mode: the early-abandoning scan over every indexed clip (no bounds).
Result<std::vector<Hit>> range_scan(const DriIndex& idx, double eps, const QueryDistance& dist,
                                    const QueryOptions& options, QueryStats* stats);
Result<std::vector<Hit>> knn_scan(const DriIndex& idx, size_t k, const QueryDistance& dist,
                                  const QueryOptions& options, QueryStats* stats);

}  // namespace mocapdb::index
