// The double-reference index (DRI) of METHOD.md §4: reference clips, every
// clip's distances to them with its own reference list M_s (database ->
// references), and per reference the FAR/NEAR id sets (references ->
// database). This header holds the plain data and its build/maintenance;
// queries are in "engine/index/dri_query.h".
//
// The index never computes a distance itself: it calls an oracle. It is
// generic over the distance; with a metric and slack 0 every query answer is
// exact, with a non-metric distance (DTW) the bounds are loosened by `slack`
// (a relaxed triangle inequality, see engine/index/bounds.h).
//
// Units: every distance is in the oracle's unit. `DriParams::omega` and
// `DriParams::benefit_eps` are fractions of `DriIndex::scale`, the median
// distance between a clip and the cluster sample S' measured at build time,
// so that the defaults fit any data set. `slack` is relative, in [0, 1).
//
// Thread-safety: the structs are plain values. Concurrent const use (queries)
// is safe; insert/remove need exclusive access.
#pragma once

#include <algorithm>
#include <cstdint>
#include <functional>
#include <limits>
#include <span>
#include <vector>

#include "engine/distance/hub_score.h"
#include "mocapdb/status.h"

namespace mocapdb::index {

using distance::hub_abandon_at;
using distance::hub_score;

using ClipId = uint64_t;
inline constexpr ClipId kNoClip = std::numeric_limits<ClipId>::max();

// d(a, b), possibly abandoned: returns +inf when the distance is provably
// > abandon_above, and otherwise the exact distance (never abandons a value
// equal to abandon_above). Must be deterministic. Called from one thread.
using PairDistance = std::function<double(ClipId a, ClipId b, double abandon_above)>;
// d(query, clip) for the current query, same abandoning contract.
using QueryDistance = std::function<double(ClipId clip, double abandon_above)>;

struct DriParams {
  uint32_t references = 32;      // M: references chosen (fewer if ω-exclusion exhausts the candidates)
  uint32_t per_clip_refs = 8;    // m_s: length of each clip's reference list M_s
  // ω, a fraction of DriIndex::scale: the FAR/NEAR margin and the ω-exclusion
  // radius. 0.5 measured best (bench_index: k-NN distances 6.5% -> 1.7% of N
  // against 0.05), mostly by spreading the references over the classes.
  double omega = 0.5;
  uint32_t cluster_sample = 64;  // |S'|: clusters (medoids) of §3.1 step 1
  uint32_t cluster_pool = 4096;  // clips drawn at random for the clustering (bounds build cost)
  uint32_t sample_queries = 64;  // |Q|: stored sample queries (database clips) for §3.2
  double benefit_eps = 0.25;     // ε of §3.2's benefit count, a fraction of DriIndex::scale
  // s in [0, 1): bounds of d(x,z) <= (d(x,y) + d(y,z)) / (1 - s), i.e.
  // LB = |a - b| - s max(a, b), UB = (a + b) / (1 - s). 0 = the paper's.
  double slack = 0;
  double min_benefit = 1.0;      // drop references abandoning fewer clips per sample query than this
  uint64_t seed = 1;
};

struct Reference {
  ClipId clip = kNoClip;
  double mu = 0;        // mean distance to the cluster sample S' (§3.3)
  double omega = 0;     // absolute ω used for this reference's FAR/NEAR sets
  uint64_t benefit = 0; // Be[r]: (clip, sample query) pairs it abandons as chosen in M_s lists
  bool active = true;   // false once its clip was removed; its data stays usable until rebuild
};

struct ClipRow {
  ClipId clip = kNoClip;
  std::vector<float> ref_dist;    // d(r_j, clip) for every reference j (size M)
  std::vector<uint16_t> ref_list; // M_s: distinct indices into references, greedy order
  // Hub reduction (k-NN ranking by d - w * radius, dri_query.h): the mean
  // distance from this clip to its DriIndex::hub_neighbors nearest indexed
  // clips, measured at build; < 0 = not measured (inserted since), then
  // DriIndex::hub_fill stands in.
  float hub_radius = -1;
};

struct SampleQuery {
  ClipId clip = kNoClip;
  std::vector<float> ref_dist;    // d(q, r_j) for every reference j (size M)
};

// Rows are a vector sorted by clip id rather than a map: contiguous for the
// query scan, binary-searchable, and walked in step with the sorted FAR/NEAR
// sets (and with LMDB's key order, so storage loads them without sorting).
struct DriIndex {
  DriParams params;
  double scale = 0;                      // unit of params.omega / params.benefit_eps (see top)
  uint64_t inserted_since_build = 0;     // the index's age, for `stats`
  std::vector<Reference> references;
  std::vector<SampleQuery> samples;
  std::vector<ClipRow> rows;             // sorted by clip, unique
  std::vector<std::vector<ClipId>> far;  // per reference: sorted clip ids with d > mu + omega
  std::vector<std::vector<ClipId>> near; // per reference: sorted clip ids with d < mu - omega
  uint32_t hub_neighbors = 0;            // k_r of the rows' hub_radius; 0 = none measured
  float hub_fill = 0;                    // radius of rows without one: the median at build
  double hub_weight = 0;                 // the default hub weight of k-NN queries (0 = plain distance)
};

// The neighbourhood radius a k-NN's hub reduction uses for `row` (>= 0).
inline double hub_radius(const DriIndex& idx, const ClipRow& row) {
  return static_cast<double>(row.hub_radius >= 0 ? row.hub_radius : idx.hub_fill);
}

// FAR/NEAR membership of a clip at stored distance `d` (pass the stored float
// value widened to double, so membership agrees with the rows exactly).
inline bool in_far(const Reference& r, double d) { return d > r.mu + r.omega; }
inline bool in_near(const Reference& r, double d) { return d < r.mu - r.omega; }

// The absolute ε used for the benefit count and for new clips' M_s.
inline double benefit_eps_abs(const DriIndex& idx) { return idx.params.benefit_eps * idx.scale; }

// §3.1–3.3 in one call: choose references, sample queries, map db -> refs,
// map refs -> db. `clips` are all clip ids (any order, unique).
// Cost: about (2|S'| + M) * N oracle calls plus small terms; single-threaded.
// Errors: InvalidArgument for no clips, duplicate ids, out-of-range params,
// or an oracle returning NaN/negative/inf for an unabandoned pair.
Result<DriIndex> build_dri(std::span<const ClipId> clips, const PairDistance& dist,
                           const DriParams& params);

// A new clip's row: `ref_dist[j]` = d(r_j, clip) for every reference
// (computed by the caller with the oracle); its M_s is chosen greedily
// against the stored sample queries. No oracle calls.
// Errors: InvalidArgument if ref_dist has the wrong size or non-finite values.
Result<ClipRow> make_row(const DriIndex& idx, ClipId clip, std::vector<float> ref_dist);

// Adds a row (from make_row) and the clip's FAR/NEAR memberships by the stored
// mu ± omega; references are not retrained. O(N + M log N).
// Errors: AlreadyExists if the clip is indexed; InvalidArgument for a malformed row.
Status insert(DriIndex& idx, ClipRow row);

// Removes a clip from the rows and every set. A reference whose clip is
// removed stays usable (active = false) until the next build.
// Errors: NotFound if the clip is not indexed.
Status remove(DriIndex& idx, ClipId clip);

// The row of `clip`, or nullptr. Valid until the next insert/remove.
const ClipRow* find_row(const DriIndex& idx, ClipId clip);

// Checks every structural invariant: rows sorted and unique with M distances
// and valid reference lists; FAR/NEAR sets sorted and exactly the rows whose
// stored distance satisfies in_far/in_near; samples sized M; an active
// reference's clip is indexed. Returns Corruption naming the first violation.
Status check_invariants(const DriIndex& idx);

}  // namespace mocapdb::index
