// The exact scan: k-nearest-neighbour and range search over a SequenceSet.
// It is the oracle every faster path (the reference index) is tested against.
//
// Results are exact and deterministic: identical (ids and distances, bit for
// bit) to the naive scans for any thread count, sorted by (score, id), where
// score = distance unless a k-NN asks for hub reduction (ScanOptions::hub).
//
// Thread-safety: the scans only read the set; several scans may run on one
// set concurrently. They start their own threads (options.threads).
#pragma once

#include <algorithm>
#include <cstdint>
#include <functional>
#include <vector>

#include "engine/distance/distance.h"
#include "engine/distance/hub_score.h"
#include "engine/distance/sequence_set.h"

namespace mocapdb::distance {

struct ScanHit {
  uint64_t id;
  double distance;
  double score;  // the ranking key: distance - hub_weight * hub[i] (k-NN), else distance
  bool operator==(const ScanHit&) const = default;
};

struct ScanStats {
  uint64_t candidates = 0;             // eligible sequences (mask, exclude_id)
  uint64_t pruned_by_lower_bound = 0;  // skipped without a distance computation
  uint64_t distances_computed = 0;     // distance computations started
  uint64_t distances_abandoned = 0;    // of those, stopped early (provably too far)
  uint64_t cells = 0;                  // DP cells evaluated
  double seconds = 0;                  // wall time of the scan
};

// Which bounds run before a DTW (ERP's and TWED's O(d) bounds always run).
enum class BoundCascade : uint8_t {
  kNone,        // no bounds: early abandoning only
  kKimKeogh,    // LB_Kim, then LB_Keogh (query vs stored envelope)
  kKimKeoghImproved,  // ... then LB_Improved's second pass
  // LB_Keogh only: for callers that bound their candidates with LB_Kim
  // themselves before handing them over (the index path, from an
  // EndpointTable), where a second LB_Kim at the then smaller radius prunes
  // almost nothing (8 of 217 602 at 5 020 clips) and costs the first cache
  // misses on the candidate's frames.
  kKeogh,
};

struct ScanOptions {
  int threads = 0;  // 0 = std::thread::hardware_concurrency()
  // Eligibility by index (1 = eligible); REQUIRES size() == set.size() when
  // set (indices past its end count as ineligible).
  const std::vector<uint8_t>* mask = nullptr;
  uint64_t exclude_id = UINT64_MAX;  // e.g. the query's own id
  BoundCascade cascade = BoundCascade::kKimKeogh;
  // kNN only: the order candidates are visited in. kByLowerBound computes
  // every candidate's bound first and visits them in increasing bound order
  // (stopping at the first bound above the k-th distance); kAsStored visits
  // them in set order. kAuto picks by measurement (bench/distance_bench.cpp):
  // by bound for ERP (an O(d) bound, sorting pays), as stored otherwise (for
  // DTW the full LB_Keogh of every candidate costs more than it saves; TWED's
  // length bound orders by length, not similarity, and loses).
  enum class VisitOrder : uint8_t { kAuto, kAsStored, kByLowerBound };
  VisitOrder order = VisitOrder::kAuto;
  // kNN only, hub reduction (CSLS): rank by score = hub_score(d(q, i),
  // hub_weight * (*hub)[i], hub_weight) instead of d, where hub[i] >= 0 is
  // sequence i's neighbourhood radius (mean distance to its nearest stored
  // sequences): a clip in a dense region ("hub", small radius) loses rank to
  // one in a sparse region. Still exact: bounds become hub_score(LB) and each
  // distance abandons at hub_abandon_at(k-th score). Off when hub is null or
  // hub_weight is 0. REQUIRES hub->size() == set.size(), finite values >= 0,
  // 0 <= hub_weight < 1.
  const std::vector<float>* hub = nullptr;
  double hub_weight = 0;
  // Optional: runs fn(task) once for every task in [0, tasks), concurrently
  // where it can, returning when all are done (e.g. the database's leased
  // query workers, whose threads are already running). Without it a scan
  // starts its threads itself (tens of microseconds each: at ~1 000 clips as
  // much as the second core gives back). A scan asks for at most its thread
  // count of tasks; each works through the candidates claimed from a shared
  // counter, so a task that starts late (or after another on the same
  // thread) finds less or nothing left.
  std::function<void(size_t tasks, const std::function<void(size_t task)>& fn)> parallel_for;
};

// The k nearest eligible sequences to q (fewer if fewer are eligible).
// Returns an empty vector (and zeroed stats) when k == 0, q.dims !=
// set.dims() or q fails check_sequence; callers that need the reason call
// check_sequence(q) themselves.
// REQUIRES: params pass check_params, every stored summary was made by
// summarize() or in place by checked_add_summarizing (checked_add verifies
// a given summary's sizes). stats may be null.
std::vector<ScanHit> knn_scan(const SequenceSet& set, SeqView q, size_t k,
                              const DistanceParams& params, const ScanOptions& options,
                              ScanStats* stats);

// Every eligible sequence within distance eps of q (inclusive); empty for a
// negative or NaN eps, and as for knn_scan.
std::vector<ScanHit> range_scan(const SequenceSet& set, SeqView q, double eps,
                                const DistanceParams& params, const ScanOptions& options,
                                ScanStats* stats);

// Baselines: the full distance to every eligible candidate, no bounds, no
// abandoning (options.cascade and options.order are ignored; options.threads
// is honoured, the answer does not depend on it). k-NN leaves out a
// candidate whose distance is +inf (it overflowed), as knn_scan does.
std::vector<ScanHit> naive_knn_scan(const SequenceSet& set, SeqView q, size_t k,
                                    const DistanceParams& params, const ScanOptions& options,
                                    ScanStats* stats);
std::vector<ScanHit> naive_range_scan(const SequenceSet& set, SeqView q, double eps,
                                      const DistanceParams& params, const ScanOptions& options,
                                      ScanStats* stats);

}  // namespace mocapdb::distance
