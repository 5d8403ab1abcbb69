// Subsequence search: where inside each stored sequence the query's motion
// occurs (a stored take may hold many motions; whole-clip DTW against it says
// little).
//
// Subsequence DTW with a free start and end in the stored sequence s and the
// whole query q as the pattern. Local cost c(i, j) = squared Euclidean
// distance between q's frame i and s's frame j. Steps, each query frame
// costed exactly once:
//   (1,1) D(i,j) = c(i,j) + D(i-1, j-1)
//   (1,2) D(i,j) = c(i,j) + D(i-1, j-2)            (skips stored frame j-1)
//   (2,1) D(i,j) = c(i,j) + c(i-1,j) + D(i-2, j-1) (query frames i-1, i on j)
// with D(-1, j) = 0 for every j (the match may begin at any stored frame; a
// (2,1) step from row -1 begins the match on query frames 0 and 1 both at j).
// So a path's slope stays within [1/2, 2]: the matched stretch is between
// about half and twice the query's length, and every match's cost is a sum of
// exactly q.frames terms (matches of different lengths compare fairly). A
// match ending at stored frame j has distance sqrt(D(n-1, j)) and begins at
// the stored frame of its path's first cell. Ties: (1,1) before (1,2) before
// (2,1), and among ends the earlier end.
//
// Several matches per sequence: the ends in increasing (distance, end) order,
// each kept when its [begin, end) overlaps no kept one (the shifted copies of
// a match overlap it), up to matches_per_sequence.
//
// No band, no ERP term and no reference index: this is an exact scan over
// every eligible sequence, pruned by a bounding-box bound (the query frames'
// squared distances to the box of the stored frames) and abandoned row by row
// once every partial sum of the last two rows exceeds the threshold. A stored
// sequence at least 4 times the query's length (and 32 frames), once a
// finite threshold bounds the search, gets a chunk bound after the box one:
// boxes of 8 frames, a DP over (query frame, chunk) that bounds every match
// ending in a chunk, and the exact DP only on the windows of frames the
// matches that may beat the threshold can use (the answers are the same;
// subsequence.cpp states why).
//
// Thread-safety: as scan.h (only reads the set; starts its own threads or
// uses options.parallel_for).
#pragma once

#include <cstdint>
#include <vector>

#include "engine/distance/scan.h"

namespace mocapdb::distance {

struct SubsequenceMatch {
  uint32_t begin = 0, end = 0;  // stored frames [begin, end)
  double distance = 0;
  bool operator==(const SubsequenceMatch&) const = default;
};

struct SubsequenceHit {
  uint64_t id = 0;
  SubsequenceMatch match;
  bool operator==(const SubsequenceHit&) const = default;
};

struct SubsequenceOptions {
  uint32_t matches_per_sequence = 1;  // >= 1
  // No box bound and no abandoning (the baseline; answers are the same).
  bool naive = false;
};

// Scratch rows for one thread; grow to the longest stored sequence, then reused.
struct SubsequenceWorkspace {
  std::vector<double> d0, d1, d2;      // D of rows i, i-1, i-2
  // The matches' begins of those rows, as doubles (exact below 2^53) so
  // that the DP's selects are all of one width and vectorise.
  std::vector<double> s0, s1, s2;
  std::vector<float> cost, cost_prev;  // c(i, .), c(i-1, .)
  std::vector<uint32_t> order;         // ends sorted by distance (several matches)
  std::vector<double> out_sq;          // the squared distance of each match returned
  uint64_t cells = 0;
};

// The best non-overlapping matches of q in s (at most max_matches, in the
// greedy order above) into `out` (cleared). With `abandon`, only matches not
// provably above abandon_above (within kBoundSlack; callers compare the
// distances themselves), and the DP stops once none can be; returns false
// when no match is left (also when s is shorter than half of q).
// REQUIRES: q.dims == s.dims, max_matches >= 1.
bool subsequence_matches(SeqView q, SeqView s, double abandon_above, uint32_t max_matches, bool abandon,
                         SubsequenceWorkspace& ws, std::vector<SubsequenceMatch>& out);

// The plain reference: the full (n x m) matrices in doubles, no abandoning,
// one best match (for tests and the benchmark's baseline); distance +inf
// when there is none (s shorter than half of q, or either empty).
SubsequenceMatch subsequence_reference(SeqView q, SeqView s);

// The k best matches over the eligible sequences (several per sequence when
// matches_per_sequence > 1), sorted by (distance, id, begin). Empty (and zeroed
// stats) when k == 0, q.dims != set.dims() or q fails check_sequence.
// Stats: pruned_by_lower_bound = sequences skipped without a DP (the box or
// chunk bound, or shorter than half the query), distances_computed = DPs run,
// distances_abandoned = those that left no match under the threshold
// (stopped early, or ran to the end without one), cells = DP cells.
std::vector<SubsequenceHit> subsequence_knn_scan(const SequenceSet& set, SeqView q, size_t k,
                                                 const SubsequenceOptions& sub, const ScanOptions& options,
                                                 ScanStats* stats);

// Every match within eps (inclusive; up to matches_per_sequence per sequence),
// sorted as above; empty for a negative or NaN eps.
std::vector<SubsequenceHit> subsequence_range_scan(const SequenceSet& set, SeqView q, double eps,
                                                   const SubsequenceOptions& sub, const ScanOptions& options,
                                                   ScanStats* stats);

}  // namespace mocapdb::distance
