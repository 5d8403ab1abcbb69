// Query parameters and results. Plain values.
#pragma once

#include <cstdint>
#include <filesystem>
#include <limits>
#include <map>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "mocapdb/clip.h"

namespace mocapdb {

// What to search with: a stored clip (by id) or a new file (embedded through
// the stored model's out-of-sample extension; never stored).
struct QueryInput {
  std::optional<ClipId> id;
  std::filesystem::path file;
  std::optional<std::filesystem::path> asf;  // for an .amc query file
  // A JSON joint mapping (canonical joint -> source joint name), as
  // ImportOptions::mapping_file takes it: when given it replaces the
  // built-in rules for this file (for a skeleton they do not map, or to
  // map it as its stored clips were imported). Ignored for a stored clip.
  std::optional<std::filesystem::path> mapping_file;
  // A stretch of the query: [from_seconds, to_seconds) counted from the
  // clip's (or file's) first frame, as Hit::match_begin_seconds counts them
  // (so a match's seconds given back select that match); unset = from the
  // start / to the end. Cut from the embedded frames: frames round(from x
  // fps) to round(to x fps) at the model's rate, within the idle-trimmed
  // range the embedding holds (QueryStats::query_from_seconds /
  // query_to_seconds give the stretch used). InvalidArgument for seconds
  // outside [0, kMaxStretchSeconds] (NaN included), a stretch empty or
  // reversed at that rate, or one holding no embedded frame (the message
  // names the embedded range); FailedPrecondition for a stored clip whose
  // embedding predates its stored trimmed start (ClipInfo::trim_begin
  // unknown; a `build` rewrites it). Not for pre-embedded queries.
  std::optional<double> from_seconds, to_seconds;
};

inline constexpr double kMaxStretchSeconds = 1e9;

struct QueryParams {
  // "": the database default. "dtw" | "erp" | "twed" | "euclidean".
  std::string distance;
  double band = -1;              // < 0: the database default
  // DTW's ERP term (BuildOptions::erp_weight): -1 = the database's, 0 =
  // plain DTW. Another weight than the index's is answered by the scan.
  double erp_weight = -1;
  // Search path. "auto": the reference index when one exists and the
  // distance matches it, else the exact scan. "exact": the cascaded exact
  // scan (lower bounds + early abandoning; the oracle). "naive": full distance
  // to every clip (benchmark baseline). "one_way": LB/UB over all references,
  // no FAR/NEAR sets (benchmark baseline). "dri": the index, error if none.
  std::string mode = "auto";
  bool include_self = false;     // a query by id excludes that clip unless set
  std::map<std::string, std::string> tag_filter;  // only clips with all these tags
  std::vector<std::pair<std::string, std::string>> tag_exclude;  // and none with any of these (key, value)
  double slack = -1;             // DTW reference-bound slack in [0, 1) (relative, see engine/index/bounds.h); < 0: the index's calibrated value
  bool exact_distance_for_ub_hits = true;  // distances for hits the upper bound accepted
  // k-NN hub reduction: rank by score = max(distance - w r_c, (1 - w)
  // distance), w = hub_weight in [0, 1), r_c the stored clip's neighbourhood
  // radius (BuildOptions::hub_neighbors): a clip gains at most the fraction w
  // of its distance, so an exact duplicate still ranks first. < 0: the
  // index's default (BuildOptions::hub_weight) when the index was built with
  // hub radii (hub_neighbors > 0, off by default) and the query's distance
  // is the index's, else 0; 0: plain distance. > 0 needs an index with hub
  // radii for this distance (FailedPrecondition otherwise) and a k-NN
  // (InvalidArgument for a range query). Every path (dri, one_way, exact,
  // naive) ranks by the same score, exactly.
  double hub_weight = -1;
  // Cores for this query, at most 256: 0 = Options::threads of the database.
  // Hits are the same for every value (the index visits candidates in fixed
  // rounds); only how rejected candidates split between
  // dropped_by_lower_bound and distances_computed, and distances_abandoned,
  // may differ (the sum of the first two does not), with more than one thread
  // also from run to run (a round goes to the helpers by its measured cost).
  // 1 suits an application running many queries at once.
  int threads = 0;
  // Subsequence search: where inside each stored clip the query's motion
  // occurs (a stored take may hold many motions), by subsequence DTW on the
  // embedded frames (engine/distance/subsequence.h: free start and end in
  // the stored clip, the whole query matched, slope within [1/2, 2], the
  // DTW part only: no band, no ERP term). An exact scan (mode auto, exact
  // or naive; "dri" / "one_way" are InvalidArgument, as are another
  // distance than DTW, a hub weight > 0 and an explicit band, ERP weight or
  // slack, which do not apply). Each hit is one match, with
  // Hit::match_begin_seconds / match_end_seconds; a clip gives up to
  // matches_per_clip non-overlapping ones (>= 1), best first.
  bool subsequence = false;
  std::uint32_t matches_per_clip = 1;
};

struct Hit {
  ClipId id = 0;
  std::string name;
  double distance = 0;
  // The ranking key (QueryParams::hub_weight; QueryStats::hub_weight says
  // which weight was used): in [(1 - w) distance, distance]; == distance
  // for range queries and without hub reduction.
  double score = 0;
  std::map<std::string, std::string> tags;
  // How the hit was decided: "distance" (computed) or "upper_bound" (accepted
  // by the reference upper bound without computing it; distance then = UB).
  std::string decided_by = "distance";
  // Subsequence queries only (else -1 and false): the matched stretch of the
  // stored clip, in seconds from its first frame, [begin, end) at the model's
  // frame rate. match_offset_known is false when the clip's embedding was written
  // before its trimmed start was stored (ClipInfo::trim_begin; a `build`
  // rewrites it): the seconds then count from the start of its idle-trimmed
  // range instead.
  double match_begin_seconds = -1, match_end_seconds = -1;
  bool match_offset_known = false;
};

struct QueryStats {
  std::string path;              // "exact_scan" | "dri" | "naive_scan" | "one_way" | "subsequence_scan" | "naive_subsequence_scan"
  std::uint64_t clips = 0;
  std::uint64_t reference_distances = 0;
  std::uint64_t dropped_by_sets = 0;
  std::uint64_t dropped_by_lower_bound = 0;
  std::uint64_t accepted_by_upper_bound = 0;
  std::uint64_t distances_computed = 0;
  std::uint64_t distances_abandoned = 0;
  // seconds_load: obtaining the database's search state (non-zero when this
  // query loaded or refreshed it: the first query after open or after a
  // commit); seconds_embed: parsing and embedding a new clip (~0 for stored
  // ids: the lookup); seconds_total includes both.
  double seconds_load = 0, seconds_embed = 0, seconds_search = 0, seconds_total = 0;
  float residual = 0;            // query's extension residual (new clips)
  std::uint32_t query_frames = 0;  // the query's embedded length (frames at the model's rate)
  // The stretch searched with (QueryInput::from_seconds / to_seconds, within
  // the embedded frames), in the same seconds; -1 for a whole clip.
  double query_from_seconds = -1, query_to_seconds = -1;
  double hub_weight = 0;         // the k-NN hub reduction weight used (0: plain distance)
  // The index paths' check of their own answers (0 when the index did not
  // run; after an "answer_check" fallback, the index pass's values):
  // reference clips (distance known) that belong among the answers but are
  // missing, and the largest slack the reference bounds of the 10 nearest
  // answers needed (> the index's slack: a bound overshot an answer).
  std::uint64_t references_missed = 0;
  double answer_slack_needed = 0;
  // k-NN on an index path: answers fewer than min(k, eligible clips) (bounds
  // of the slack that did not hold pruned some); fails the check too.
  std::uint64_t answers_short = 0;
  // Mode auto only, why the exact scan answered although the index could
  // have (path "exact_scan"; "" when it did not): "query_length", a DTW
  // query shorter than half the 1st percentile of the indexed clips'
  // lengths in frames or longer than their 99th (about the lengths the
  // slack was calibrated on; the index is not tried), "tag_filter", the
  // tag filter keeps under half of the clips for a DTW k-NN (the slack was
  // calibrated unfiltered) or under 25 % otherwise (the scan then costs
  // less; the index is not tried), or "answer_check",
  // the index's check of its answers failed (a reference missed, or the
  // nearest answers needed more than 0.9 of the slack; distances and
  // counts are of both passes).
  std::string fallback;
};

struct QueryResult {
  std::vector<Hit> hits;         // ascending score (= distance unless hub reduction), ties by id
  QueryStats stats;
};

}  // namespace mocapdb
