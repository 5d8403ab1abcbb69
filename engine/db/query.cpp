// knn / range: embed the query (stored clip or new file), then one of the
// search paths: the index (DRI), the one-way reference baseline, the cascaded
// exact scan (the oracle) or the naive scan.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <new>
#include <span>

#include "engine/db/database_impl.h"
#include "engine/db/round_workers.h"
#include "engine/distance/cascade.h"
#include "engine/distance/lower_bounds.h"
#include "engine/distance/scan.h"
#include "engine/distance/subsequence.h"
#include "engine/index/dri_query.h"

namespace mocapdb::db {
namespace {

double now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

// A k-NN round goes to the helpers only when it would take >= 50 us in
// turn: a helper's wake-up is tens of microseconds, and a round handed over
// abandons at a looser radius without the in-turn prefetching (docs/INDEX.md,
// session 15: between the 30 and 60 us that were measured). Test seam:
// MOCAPDB_QUERY_BATCH_MIN_SECONDS overrides it (0: every round after the
// first two is handed over), so that tests reach handed-over rounds on a
// machine of any speed.
double batch_min_seconds() {
  constexpr double kDefault = 50e-6;
  const char* value = std::getenv("MOCAPDB_QUERY_BATCH_MIN_SECONDS");
  if (value == nullptr) return kDefault;
  char* end = nullptr;
  const double seconds = std::strtod(value, &end);
  return end != value && seconds >= 0 ? seconds : kDefault;
}

// Mode auto under a tag filter (run_query): the index answers a DTW k-NN
// only when the filter keeps at least half of the clips, anything else
// when it keeps at least 25 % (the scan's cost falls with the share, the
// index's bounds pass does not). Measured on the 50 000-clip file and the
// dev data (docs/INDEX.md, "Tag filters"): under 50 % the index lost
// recall there (0.96 at 48 %) and the scan was as fast; above, the scan
// costs up to 1.65x the index on the dev data for no recall.
constexpr double kFilterShareForDtwKnn = 0.5;
constexpr double kFilterShareForIndex = 0.25;

enum class Path { kExact, kNaive, kDri, kOneWay };

Result<Path> choose_path(const std::string& mode, bool index_usable) {
  if (mode == "auto") return index_usable ? Path::kDri : Path::kExact;
  if (mode == "exact") return Path::kExact;
  if (mode == "naive") return Path::kNaive;
  if (mode == "dri" || mode == "one_way") {
    if (!index_usable)
      return Status::FailedPrecondition("mode " + mode +
                                        " needs a reference index built for this model and distance: run build");
    return mode == "dri" ? Path::kDri : Path::kOneWay;
  }
  return Status::InvalidArgument("unknown query mode '" + mode + "' (auto, exact, naive, dri, one_way)");
}

const char* path_name(Path p) {
  switch (p) {
    case Path::kExact: return "exact_scan";
    case Path::kNaive: return "naive_scan";
    case Path::kDri: return "dri";
    case Path::kOneWay: return "one_way";
  }
  return "?";
}

// A scan's options on the query's leased workers (which outlive it).
distance::ScanOptions scan_options(RoundWorkers& workers, const std::vector<std::uint8_t>& mask, ClipId exclude) {
  distance::ScanOptions so;
  so.threads = static_cast<int>(workers.size());
  if (workers.size() > 1)
    so.parallel_for = [&workers](std::size_t tasks, const std::function<void(std::size_t)>& fn) {
      workers.run(tasks, [&](std::size_t task, std::size_t) { fn(task); });
    };
  so.mask = mask.empty() ? nullptr : &mask;
  so.exclude_id = exclude;
  return so;
}

bool has_stretch(const QueryInput& q) { return q.from_seconds.has_value() || q.to_seconds.has_value(); }

std::string two_decimals(double x) {
  char text[32];
  std::snprintf(text, sizeof text, "%.2f", x);
  return text;
}

// QueryInput::from_seconds / to_seconds: qv (the embedded frames, the first
// of which is the clip's frame trim_begin at fps) cut to the stretch.
Status cut_query(const QueryInput& q, std::uint32_t trim_begin, double fps, distance::SeqView& qv, QueryStats& stats) {
  if (!has_stretch(q)) return Status::OK();
  for (const std::optional<double>& x : {q.from_seconds, q.to_seconds})
    if (x && !(*x >= 0 && *x <= kMaxStretchSeconds))
    {
      char got[32];
      std::snprintf(got, sizeof got, "%g", *x);
      return Status::InvalidArgument(std::string("a query stretch's seconds must lie in [0, 1e9], got ") + got);
    }
  const auto seconds = two_decimals;
  const std::int64_t held_begin = trim_begin, held_end = held_begin + qv.frames;
  const std::int64_t first = q.from_seconds ? std::llround(*q.from_seconds * fps) : held_begin;
  const std::int64_t last = q.to_seconds ? std::llround(*q.to_seconds * fps) : held_end;
  if (q.from_seconds && q.to_seconds && first >= last)
    return Status::InvalidArgument("the query stretch " + seconds(*q.from_seconds) + "-" + seconds(*q.to_seconds) +
                                   " s is empty (from must come before to, by a frame at " + seconds(fps) + " fps)");
  const std::int64_t lo = std::max(first, held_begin), hi = std::min(last, held_end);
  if (lo >= hi)
    return Status::InvalidArgument(
        "the query stretch " + (q.from_seconds ? seconds(*q.from_seconds) : std::string("start")) + "-" +
        (q.to_seconds ? seconds(*q.to_seconds) : std::string("end")) + " s holds none of the clip's embedded frames (" +
        seconds(static_cast<double>(held_begin) / fps) + "-" + seconds(static_cast<double>(held_end) / fps) +
        " s, after idle trimming)");
  qv = distance::SeqView{qv.data + static_cast<std::size_t>(lo - held_begin) * qv.dims,
                         static_cast<std::uint32_t>(hi - lo), qv.dims};
  stats.query_from_seconds = static_cast<double>(lo) / fps;
  stats.query_to_seconds = static_cast<double>(hi) / fps;
  return Status::OK();
}

}  // namespace

Status DatabaseImpl::subsequence_search(const SearchState& st, distance::SeqView qv, std::size_t k, double eps,
                                        const distance::DistanceParams& dp, const QueryParams& params,
                                        const std::vector<std::uint8_t>& mask, ClipId exclude, int threads,
                                        QueryResult& result) const {
  if (params.mode != "auto" && params.mode != "exact" && params.mode != "naive")
    return Status::InvalidArgument("a subsequence query is an exact scan: mode auto, exact or naive, not " +
                                   params.mode);
  if (dp.kind != distance::DistanceKind::kDtw)
    return Status::InvalidArgument("a subsequence query uses DTW, not " + std::string(distance::distance_name(dp.kind)));
  if (params.hub_weight > 0) return Status::InvalidArgument("hub weight does not apply to subsequence queries");
  if (params.band >= 0 || params.erp_weight >= 0 || params.slack >= 0)
    return Status::InvalidArgument("band, ERP weight and slack do not apply to subsequence queries (no band: the "
                                   "path's slope is limited instead; no ERP term; no index)");
  if (params.matches_per_clip == 0) return Status::InvalidArgument("matches per clip must be at least 1");
  const QueryWorkerPool::Lease lease = query_workers(threads);
  RoundWorkers& workers = lease->workers;
  const distance::ScanOptions so = scan_options(workers, mask, exclude);
  distance::SubsequenceOptions sub;
  sub.matches_per_sequence = params.matches_per_clip;
  sub.naive = params.mode == "naive";
  distance::ScanStats ss;
  const std::vector<distance::SubsequenceHit> hits =
      k ? distance::subsequence_knn_scan(st.seqs, qv, k, sub, so, &ss)
        : distance::subsequence_range_scan(st.seqs, qv, eps, sub, so, &ss);
  result.stats.path = sub.naive ? "naive_subsequence_scan" : "subsequence_scan";
  result.stats.clips = st.seqs.size();
  result.stats.dropped_by_lower_bound = ss.pruned_by_lower_bound;
  result.stats.distances_computed = ss.distances_computed;
  result.stats.distances_abandoned = ss.distances_abandoned;
  const double fps = st.model->spec().features.fps;
  for (const distance::SubsequenceHit& f : hits) {
    Hit h;
    h.id = f.id;
    h.distance = h.score = f.match.distance;
    std::uint32_t offset = 0;
    if (auto it = st.clips.find(h.id); it != st.clips.end()) {
      h.name = it->second.name;
      h.tags = it->second.tags;
      h.match_offset_known = it->second.trim_begin != kUnknownTrimBegin;
      if (h.match_offset_known) offset = it->second.trim_begin;
    } else {
      h.match_offset_known = false;
    }
    h.match_begin_seconds = static_cast<double>(offset + f.match.begin) / fps;
    h.match_end_seconds = static_cast<double>(offset + f.match.end) / fps;
    result.hits.push_back(std::move(h));
  }
  return Status::OK();
}

Result<QueryResult> DatabaseImpl::run_query(const QueryInput& q, std::size_t k, double eps, const QueryParams& params,
                                            const EmbeddedQuery* embedded) const {
  const double t0 = now();
  QueryResult result;
  auto txn = env_->begin_read();
  if (!txn.ok()) return txn.status();
  auto got = search_state(*txn);
  if (!got.ok()) return got.status();
  txn->end();  // the cached state is self-contained
  const double t_loaded = now();
  result.stats.seconds_load = t_loaded - t0;
  const SearchState& st = **got;
  if (!st.model) return Status::FailedPrecondition("no embedding model yet: run `mocapdb build` first");
  auto dparams = query_distance_params(st.params, params);
  if (!dparams.ok()) return dparams.status();
  if (params.threads < 0 || params.threads > RoundWorkers::kMaxThreads)
    return Status::InvalidArgument("threads must be in [0, " + std::to_string(RoundWorkers::kMaxThreads) +
                                   "] (0: the database's setting), got " + std::to_string(params.threads));
  const int query_threads = params.threads > 0 ? params.threads : threads();
  const distance::DistanceParams dp = *dparams;

  // The query sequence.
  std::vector<float> owned;
  distance::SeqView qv;
  ClipId exclude = index::kNoClip;
  if (q.id) {
    const std::uint32_t pos = st.seq_of(*q.id);
    if (pos == SearchState::kNoSeq)
      return st.clips.count(*q.id) ? Status::FailedPrecondition("clip " + std::to_string(*q.id) + " has no embedding")
                                   : Status::NotFound("clip " + std::to_string(*q.id));
    qv = st.seqs.view(pos);
    if (!params.include_self) exclude = *q.id;
    if (has_stretch(q)) {
      const auto clip = st.clips.find(*q.id);
      const std::uint32_t trim_begin = clip == st.clips.end() ? kUnknownTrimBegin : clip->second.trim_begin;
      if (trim_begin == kUnknownTrimBegin)
        return Status::FailedPrecondition("clip " + std::to_string(*q.id) +
                                          "'s embedding predates its stored trimmed start, so its seconds are unknown: "
                                          "run `mocapdb build` to rewrite it");
      MOCAPDB_RETURN_IF_ERROR(cut_query(q, trim_begin, st.model->spec().features.fps, qv, result.stats));
    }
  } else if (embedded) {
    if (has_stretch(q)) return Status::InvalidArgument("a query stretch applies to stored clips and files");
    if (embedded->seq.dims != st.model->dims())
      return Status::InvalidArgument("embedded query has " + std::to_string(embedded->seq.dims) +
                                     " dimensions, the model " + std::to_string(st.model->dims()));
    qv = embedded->seq;
    result.stats.residual = embedded->residual;
  } else {
    ImportOptions io;
    io.asf = q.asf;
    io.mapping_file = q.mapping_file;
    auto ctx = make_prepare_context(io, st.model->spec().features.fps, st.model);
    if (!ctx.ok()) return ctx.status();
    auto prepared = prepare_clip(q.file, *ctx);
    if (!prepared.ok()) return prepared.status();
    owned = std::move(prepared->embedded->values);
    qv = distance::SeqView{owned.data(), prepared->embedded->frames, prepared->embedded->dims};
    result.stats.residual = prepared->embedded->residual_mean;
    MOCAPDB_RETURN_IF_ERROR(
        cut_query(q, prepared->embedded->trim_begin, st.model->spec().features.fps, qv, result.stats));
  }
  const double t1 = now();
  result.stats.seconds_embed = t1 - t_loaded;
  result.stats.query_frames = qv.frames;

  std::vector<std::uint8_t> mask;
  if (!params.tag_filter.empty() || !params.tag_exclude.empty()) mask = st.tag_mask(params.tag_filter, params.tag_exclude);
  if (params.subsequence) {
    MOCAPDB_RETURN_IF_ERROR(subsequence_search(st, qv, k, eps, dp, params, mask, exclude, query_threads, result));
    const double t2 = now();
    result.stats.seconds_search = t2 - t1;
    result.stats.seconds_total = t2 - t0;
    return result;
  }
  const bool index_usable = st.index && st.index->kind == dp.kind &&
                            (dp.kind != distance::DistanceKind::kDtw || (st.index->dparams.band == dp.band &&
                                                                         st.index->dparams.erp_factor() == dp.erp_factor()));
  auto path = choose_path(params.mode, index_usable);
  if (!path.ok()) return path.status();
  // The slack was calibrated on stored clips as queries: a query much
  // shorter or longer than nearly all of them meets bounds that were never
  // measured for it (DTW's path sum grows with the longer sequence's length).
  // (A metric's bounds hold for any query.)
  const double index_slack = !index_usable ? 0 : params.slack >= 0 ? params.slack : st.index->dri.params.slack;
  if (params.mode == "auto" && *path == Path::kDri && !distance::is_metric(dp.kind) &&
      (qv.frames < st.index->query_frames_lo || qv.frames > st.index->query_frames_hi)) {
    path = Path::kExact;
    result.stats.fallback = "query_length";
  }
  // A tag filter: the index's bounds pass reads every indexed row whatever
  // the filter keeps, the exact scan only the kept clips; and a DTW k-NN's
  // slack was calibrated on unfiltered queries, whose k-th neighbour a
  // filter moves farther away, where the bounds fail more often (50 000
  // clips, Round-12 defaults: recall 0.96 at a filter keeping 48 %, 0.997
  // at 40 %, 0.993 at 85 %; docs/INDEX.md, session 17).
  if (params.mode == "auto" && *path == Path::kDri && !mask.empty()) {
    const auto kept = static_cast<double>(std::count(mask.begin(), mask.end(), std::uint8_t{1}));
    const double share = st.seqs.size() == 0 ? 1.0 : kept / static_cast<double>(st.seqs.size());
    const bool recall_rule = k > 0 && !distance::is_metric(dp.kind);
    if (share < (recall_rule ? kFilterShareForDtwKnn : kFilterShareForIndex)) {
      path = Path::kExact;
      result.stats.fallback = "tag_filter";
    }
  }
  // Hub reduction: the stored radii were measured under the index's distance.
  const bool hubs_usable = index_usable && st.index->dri.hub_neighbors > 0;
  if (!(params.hub_weight < 1) || std::isnan(params.hub_weight))
    return Status::InvalidArgument("hub weight must be below 1 (< 0: the index's default), got " +
                                   std::to_string(params.hub_weight));
  if (params.hub_weight > 0 && k == 0) return Status::InvalidArgument("hub weight applies to k-NN queries, not range");
  if (params.hub_weight > 0 && !hubs_usable)
    return Status::FailedPrecondition(
        "hub weight needs an index with hub radii for this distance and band: run build (--hub-neighbors > 0)");
  const double hub_weight = k == 0 || !hubs_usable ? 0.0 : params.hub_weight < 0 ? st.index->dri.hub_weight : params.hub_weight;
  result.stats.hub_weight = hub_weight;
  result.stats.path = path_name(*path);
  result.stats.clips = st.seqs.size();

  struct Found {
    ClipId id;
    double distance, score;
    bool by_upper_bound;
  };
  std::vector<Found> found;
  // The query's cores (the scans' tasks; the index's reference distances
  // and candidate rounds), leased with their helpers already started.
  const QueryWorkerPool::Lease lease = query_workers(query_threads);
  RoundWorkers& workers = lease->workers;
  const auto scan = [&](Path scan_path) {
    distance::ScanOptions so = scan_options(workers, mask, exclude);
    if (hub_weight > 0) {
      so.hub = &st.index->hub_by_seq;
      so.hub_weight = hub_weight;
    }
    distance::ScanStats ss;
    std::vector<distance::ScanHit> hits;
    if (scan_path == Path::kExact)
      hits = k ? distance::knn_scan(st.seqs, qv, k, dp, so, &ss) : distance::range_scan(st.seqs, qv, eps, dp, so, &ss);
    else
      hits = k ? distance::naive_knn_scan(st.seqs, qv, k, dp, so, &ss)
               : distance::naive_range_scan(st.seqs, qv, eps, dp, so, &ss);
    found.clear();
    for (const auto& h : hits) found.push_back({h.id, h.distance, h.score, false});
    result.stats.path = path_name(scan_path);
    result.stats.dropped_by_lower_bound += ss.pruned_by_lower_bound;
    result.stats.distances_computed += ss.distances_computed;
    result.stats.distances_abandoned += ss.distances_abandoned;
  };
  if (*path == Path::kExact || *path == Path::kNaive) {
    scan(*path);
  } else {
    const IndexState& idx = *st.index;
    // The M reference distances (full distances, nothing to abandon
    // against: the largest fixed cost of an index query) and the candidate
    // rounds go to the query's workers.
    std::vector<WorkerScratch>& scratch = lease->scratch;
    for (WorkerScratch& w : scratch) w.counters = {};
    std::vector<float> qref(idx.refs.size());
    workers.run(idx.refs.size(), [&](std::size_t j, std::size_t w) {
      qref[j] = static_cast<float>(distance::compute(qv, idx.refs[j].view(), dp, distance::kInfinity, scratch[w].workspace));
    });
    // Each candidate goes through the exact scan's cascade: LB_Kim (unless
    // the endpoint table below already applied it), LB_Keogh against its
    // stored envelope (abandoning at the radius, its per-row terms handed to
    // the DTW as a suffix bound), then the abandoning DTW. Clips a bound
    // rejects are counted as dropped by a lower bound, not as distances
    // computed.
    const bool endpoints_usable =
        dp.kind == distance::DistanceKind::kDtw && idx.endpoints.size() == idx.dri.rows.size();
    const distance::Cascade cascade(st.seqs, qv, dp,
                                    endpoints_usable ? distance::BoundCascade::kKeogh : distance::BoundCascade::kKimKeogh);
    const auto candidate_distance = [&](ClipId c, double abandon, std::size_t w) {
      const std::uint32_t pos = st.seq_of(c);
      if (pos == SearchState::kNoSeq) return distance::kInfinity;
      return cascade.evaluate(pos, abandon, scratch[w].workspace, scratch[w].counters);
    };
    index::QueryDistance qd = [&](ClipId c, double abandon) { return candidate_distance(c, abandon, 0); };
    index::QueryOptions qo;
    qo.exact_distance_for_upper_bound_hits = params.exact_distance_for_ub_hits;
    qo.slack = params.slack;
    qo.exclude = exclude;
    qo.columns = &idx.columns;
    qo.hub_weight = hub_weight;
    if (endpoints_usable)
      // LB_Kim from the compact table, plus the ERP term's sums bound: most
      // of the candidates they drop would otherwise cost a cache miss each
      // on their scattered sequences (the ERP part: 50 020 clips, p50 7.0
      // -> 5.6 ms, docs/INDEX.md).
      qo.row_lower_bound = [&](std::size_t row) {
        const std::uint32_t pos = st.seq_of(idx.columns.ids[row]);
        return pos == SearchState::kNoSeq ? distance::kInfinity : cascade.endpoint_bound(idx.endpoints, row, pos);
      };
    // The same bounds a block of rows at a time: the table holds each row's
    // ERP sums, and a row without a sequence has a missing entry (+inf).
    static_assert(index::QueryOptions::kRowBoundBlock == distance::EndpointTable::kLanes);
    if (endpoints_usable && idx.endpoints.has_sums())
      qo.row_lower_bounds_block = [&](std::size_t first, double* out) {
        cascade.endpoint_bounds_block(idx.endpoints, first / distance::EndpointTable::kLanes, out);
      };
    qo.batch_min_seconds = batch_min_seconds();
    if (workers.size() > 1) {
      qo.distance_batch = [&](std::span<const ClipId> clips, double abandon, std::span<double> out) {
        workers.run(clips.size(), [&](std::size_t i, std::size_t w) { out[i] = candidate_distance(clips[i], abandon, w); });
      };
      qo.parallel_for = [&](std::size_t parts, const std::function<void(std::size_t)>& fn) {
        workers.run(parts, [&](std::size_t part, std::size_t) { fn(part); });
      };
    }
    qo.prefetch = [&](ClipId c, int stage) {
      const std::uint32_t pos = st.seq_of(c);
      if (pos == SearchState::kNoSeq) return;
      if (stage == 0) cascade.prefetch_entry(pos);
      else if (stage == 1) cascade.prefetch_frames(pos);
      else cascade.prefetch(pos);
    };
    if (!params.tag_filter.empty() || !params.tag_exclude.empty())
      qo.filter = [&](ClipId c) {  // indexed clips without a current embedding are no answer either way
        const std::uint32_t pos = st.seq_of(c);
        return pos != SearchState::kNoSeq && mask[pos] != 0;
      };
    index::QueryStats qs;
    Result<std::vector<index::Hit>> hits = Status::Aborted("unset");
    if (*path == Path::kDri)
      hits = k ? index::knn_query(idx.dri, qref, k, qd, qo, &qs) : index::range_query(idx.dri, qref, eps, qd, qo, &qs);
    else
      hits = k ? index::knn_query_one_way(idx.dri, qref, k, qd, qo, &qs)
               : index::range_query_one_way(idx.dri, qref, eps, qd, qo, &qs);
    if (!hits.ok()) return hits.status();
    for (const auto& h : *hits) found.push_back({h.clip, h.distance, h.score, h.by_upper_bound});
    result.stats.reference_distances = idx.refs.size();
    result.stats.dropped_by_sets = qs.dropped_by_sets;
    std::uint64_t cascade_pruned = 0;
    for (const WorkerScratch& w : scratch) cascade_pruned += w.counters.pruned;
    result.stats.dropped_by_lower_bound = qs.dropped_by_lower_bound + cascade_pruned;
    result.stats.accepted_by_upper_bound = qs.accepted_by_upper_bound;
    result.stats.distances_computed = qs.distances_computed - cascade_pruned;
    result.stats.distances_abandoned = qs.distances_abandoned - cascade_pruned;
    result.stats.references_missed = qs.references_missed;
    result.stats.answer_slack_needed = qs.answer_slack_needed;
    result.stats.answers_short = qs.answers_short;
    // The index's answers rest on the slack's relaxed bounds, calibrated on
    // queries like the stored clips. Where this query's own answers show
    // those bounds failing, auto answers by the exact scan instead (the
    // counts then cover both passes).
    if (params.mode == "auto" && index::answer_check_failed(qs, index_slack)) {
      result.stats.fallback = "answer_check";
      scan(Path::kExact);
    }
  }
  for (const Found& f : found) {
    Hit h;
    h.id = f.id;
    h.distance = f.distance;
    h.score = f.score;
    h.decided_by = f.by_upper_bound && !params.exact_distance_for_ub_hits ? "upper_bound" : "distance";
    if (auto it = st.clips.find(h.id); it != st.clips.end()) {
      h.name = it->second.name;
      h.tags = it->second.tags;
    }
    result.hits.push_back(std::move(h));
  }
  const double t2 = now();
  result.stats.seconds_search = t2 - t1;
  result.stats.seconds_total = t2 - t0;
  return result;
}

// Queries allocate per-worker scratch as they go: an allocation that fails
// (on any worker; RoundWorkers hands it to this thread) is a status, not a
// crash of the embedding application.
Result<QueryResult> DatabaseImpl::run_query_or_status(const QueryInput& q, std::size_t k, double eps,
                                                      const QueryParams& params, const EmbeddedQuery* embedded) const {
  return out_of_memory_is_status("query", [&] { return run_query(q, k, eps, params, embedded); });
}

Result<QueryResult> DatabaseImpl::knn(const QueryInput& q, std::size_t k, const QueryParams& params) const {
  if (k == 0) return Status::InvalidArgument("k must be at least 1");
  return run_query_or_status(q, k, 0, params);
}

Result<QueryResult> DatabaseImpl::range(const QueryInput& q, double eps, const QueryParams& params) const {
  if (!(eps >= 0) || !std::isfinite(eps)) return Status::InvalidArgument("range must be a finite number >= 0");
  return run_query_or_status(q, 0, eps, params);
}

}  // namespace mocapdb::db
