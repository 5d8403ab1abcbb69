// evaluate: leave-one-out retrieval quality against a class tag.
//
// For every query clip (all clips having the tag, or a seeded sample):
//  * the chosen path (params.mode) answers k-NN(k): P@1, P@k, recall@k and
//    its recall against the exact scan's k-NN; time per query;
//  * the exact full ranking (every distance) gives R-precision and average
//    precision (mAP), so those measure the distance itself, not the path
//    (ranked by the k-NN's score when it used hub reduction);
//  * with range > 0, a range query on the chosen path: precision and recall.
// With params.subsequence every query is a subsequence query (its clips ranked
// by their best match, the full ranking too), so the scores are those of
// finding the query's motion inside the stored clips.
// Relevant = another clip with the same value of the tag ("a,b": all of them).
// With `across` every query sees, on every path and in the full ranking, only
// the clips whose value of that tag differs from its own (QueryParams::
// tag_exclude), and relevant counts only those.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>
#include <limits>
#include <numeric>
#include <random>
#include <set>
#include <sstream>

#include "engine/core/portable_random.h"
#include "engine/db/database_impl.h"
#include "engine/db/tag_rules.h"
#include "engine/distance/scan.h"
#include "engine/distance/subsequence.h"

namespace mocapdb::db {
namespace {

double now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

struct Acc {
  EvalClassScores s;
  void add(double p1, double pk, double rp, double ap, double rk, double rangep, double ranger) {
    ++s.queries;
    s.precision_at_1 += p1;
    s.precision_at_k += pk;
    s.r_precision += rp;
    s.mean_average_precision += ap;
    s.recall_at_k += rk;
    s.range_precision += rangep;
    s.range_recall += ranger;
  }
  EvalClassScores mean() const {
    EvalClassScores m = s;
    if (!s.queries) return m;
    double n = static_cast<double>(s.queries);
    m.precision_at_1 /= n;
    m.precision_at_k /= n;
    m.r_precision /= n;
    m.mean_average_precision /= n;
    m.recall_at_k /= n;
    m.range_precision /= n;
    m.range_recall /= n;
    return m;
  }
};

}  // namespace

Result<EvalReport> DatabaseImpl::evaluate(const EvalOptions& o) const {
  return out_of_memory_is_status("eval", [&] { return evaluate_all(o); });
}

Result<EvalReport> DatabaseImpl::evaluate_all(const EvalOptions& o) const {
  if (o.k == 0) return Status::InvalidArgument("k must be at least 1");
  if (!std::isfinite(o.range)) return Status::InvalidArgument("range must be a finite number");
  auto keys = split_tag_keys(o.tag);
  if (keys.empty()) return Status::InvalidArgument("eval needs --tag KEY");
  if (std::find(keys.begin(), keys.end(), o.across) != keys.end())
    return Status::InvalidArgument("--across " + o.across + " is part of the class (--tag " + o.tag +
                                   "): no query would have a relevant clip");
  // The exact full ranking and the relevant counts follow `across` only.
  if (!o.params.tag_filter.empty() || !o.params.tag_exclude.empty())
    return Status::InvalidArgument("eval takes no tag filter (use across)");
  // A subsequence query ranks clips by their best match; more matches per
  // clip would count a clip several times.
  if (o.params.subsequence && o.params.matches_per_clip != 1)
    return Status::InvalidArgument("eval ranks clips: one subsequence match per clip");
  auto txn = env_->begin_read();
  if (!txn.ok()) return txn.status();
  auto got = search_state(*txn);
  if (!got.ok()) return got.status();
  txn->end();
  const SearchState& st = **got;
  if (!st.model) return Status::FailedPrecondition("no embedding model yet: run `mocapdb build` first");

  std::unordered_map<ClipId, std::string> cls;
  std::map<std::string, std::size_t> class_size;
  std::map<std::pair<std::string, std::string>, std::size_t> same_condition;  // (class, across value) -> clips
  std::vector<ClipId> stored_queries;
  for (std::size_t i = 0; i < st.seqs.size(); ++i) {
    ClipId id = st.seqs.id(i);
    const auto clip = st.clips.find(id);
    if (clip == st.clips.end()) continue;  // an embedding without its clip record (damage): no class, no query
    auto c = tag_class(clip->second.tags, keys);
    if (c.empty()) continue;
    cls[id] = c;
    ++class_size[c];
    if (!o.across.empty()) {
      auto a = clip->second.tags.find(o.across);
      if (a == clip->second.tags.end()) continue;  // no condition to cross: not a query
      ++same_condition[{c, a->second}];
    }
    stored_queries.push_back(id);
  }
  if (stored_queries.empty())
    return Status::FailedPrecondition("no embedded clip has the tag '" + o.tag + "'" +
                                      (o.across.empty() ? "" : " and the tag '" + o.across + "'"));
  // Relevant clips of a query of class c (and across value `condition`):
  // the stored clips of c (of another condition), the query itself excluded.
  const auto relevant_for = [&](const std::string& c, const std::string* condition, bool stored) -> std::size_t {
    const auto size = class_size.find(c);
    if (size == class_size.end()) return 0;
    std::size_t n = size->second;
    if (condition) {
      const auto same = same_condition.find({c, *condition});
      n -= same == same_condition.end() ? 0 : same->second;
    } else if (stored) {
      --n;
    }
    return n;
  };

  // A query: a stored clip (leave-one-out) or a held-out file.
  struct Query {
    QueryInput in;
    std::string cls, condition;  // condition: its value of `across` ("" without)
    std::size_t relevant = 0;
    distance::SeqView seq;       // its embedding (a file's, owned by the caller)
    std::optional<EmbeddedQuery> file;  // a file's, handed to the query (not read again)
    std::size_t position = 0;           // in the queries as given (misses are reported in that order)
  };
  auto dparams = query_distance_params(st.params, o.params);
  if (!dparams.ok()) return dparams.status();
  const distance::DistanceParams dp = *dparams;

  EvalReport report;
  Acc overall, large;
  std::map<std::string, Acc> per;
  std::vector<double> times;
  double recall_vs_exact = 0, distances = 0;
  std::vector<std::uint8_t> mask;  // with `across`: the clips a query is ranked against
  std::vector<std::size_t> miss_positions;  // Query::position of each miss
  const auto score = [&](const Query& q) -> Status {
    if (cancel_requested(o.cancel)) return Status::Cancelled("eval cancelled");
    const std::string& c = q.cls;
    QueryParams qp = o.params;
    qp.include_self = false;
    const std::size_t relevant = q.relevant;
    mask.clear();
    if (!o.across.empty()) {
      qp.tag_exclude.emplace_back(o.across, q.condition);
      mask.assign(st.seqs.size(), 1);
      for (std::size_t i = 0; i < st.seqs.size(); ++i) {
        auto clip = st.clips.find(st.seqs.id(i));
        if (clip == st.clips.end()) {  // as the query path's filter: unknown clips are no answer
          mask[i] = 0;
          continue;
        }
        auto a = clip->second.tags.find(o.across);
        mask[i] = a == clip->second.tags.end() || a->second != q.condition;
      }
    }
    double t0 = now();
    auto r = run_query_or_status(q.in, o.k, 0, qp, q.file ? &*q.file : nullptr);
    times.push_back(now() - t0);
    if (!r.ok()) return r.status();
    if (!r->stats.fallback.empty()) ++report.fallbacks;
    else report.path = r->stats.path;
    distances += static_cast<double>(r->stats.distances_computed + r->stats.reference_distances);
    // Exact full ranking (all distances, no pruning) for R-precision, AP and the path's recall.
    distance::ScanOptions so;
    so.threads = threads();
    if (q.in.id) so.exclude_id = *q.in.id;
    so.mask = mask.empty() ? nullptr : &mask;
    report.hub_weight = r->stats.hub_weight;
    if (r->stats.hub_weight > 0 && st.index) {  // knn checked the index's radii apply
      so.hub = &st.index->hub_by_seq;
      so.hub_weight = r->stats.hub_weight;
    }
    std::vector<ClipId> ranking;  // every eligible clip, nearest first
    ranking.reserve(st.seqs.size());
    if (o.params.subsequence) {  // each clip's best match (the scan is exact: its prunes lose no answer)
      for (const auto& h : distance::subsequence_knn_scan(st.seqs, q.seq, st.seqs.size(), {}, so, nullptr))
        ranking.push_back(h.id);
    } else {
      for (const auto& h : distance::naive_knn_scan(st.seqs, q.seq, st.seqs.size(), dp, so, nullptr))
        ranking.push_back(h.id);
    }
    auto is_rel = [&](ClipId id) {
      auto it = cls.find(id);
      return it != cls.end() && it->second == c;
    };
    double p1 = !r->hits.empty() && is_rel(r->hits[0].id) ? 1 : 0;
    if (p1 == 0) {
      EvalMiss miss;
      miss.query = q.in;
      miss.query_class = c;
      miss.distance = std::numeric_limits<double>::infinity();
      if (!r->hits.empty()) {
        const Hit& top = r->hits[0];
        miss.answer = top.id;
        miss.answer_name = top.name;
        const auto it = cls.find(top.id);
        if (it != cls.end()) miss.answer_class = it->second;
        miss.distance = top.distance;
      }
      report.misses.push_back(std::move(miss));
      miss_positions.push_back(q.position);
    }
    std::size_t hits_k = 0;
    for (const auto& h : r->hits) hits_k += is_rel(h.id);
    double pk = static_cast<double>(hits_k) / static_cast<double>(o.k);
    double rk = static_cast<double>(hits_k) / static_cast<double>(relevant);
    std::size_t seen = 0, rel_seen = 0, rel_in_r = 0;
    double ap = 0;
    for (ClipId id : ranking) {
      ++seen;
      if (is_rel(id)) {
        ++rel_seen;
        ap += static_cast<double>(rel_seen) / static_cast<double>(seen);
      }
      if (seen == relevant) rel_in_r = rel_seen;
    }
    if (seen < relevant) rel_in_r = rel_seen;  // a subsequence ranking leaves out clips too short to match
    ap /= static_cast<double>(relevant);
    double rp = static_cast<double>(rel_in_r) / static_cast<double>(relevant);
    std::set<ClipId> exact_k;
    for (std::size_t i = 0; i < ranking.size() && i < o.k; ++i) exact_k.insert(ranking[i]);
    std::size_t agree = 0;
    for (const auto& h : r->hits) agree += exact_k.count(h.id);
    recall_vs_exact += exact_k.empty() ? 1.0 : static_cast<double>(agree) / static_cast<double>(exact_k.size());
    double rangep = 0, ranger = 0;
    if (o.range > 0) {
      QueryParams range_params = qp;
      range_params.hub_weight = -1;  // range queries rank by plain distance (an explicit weight is refused there)
      auto rr = run_query_or_status(q.in, 0, o.range, range_params, q.file ? &*q.file : nullptr);
      if (!rr.ok()) return rr.status();
      std::size_t rel = 0;
      for (const auto& h : rr->hits) rel += is_rel(h.id);
      rangep = rr->hits.empty() ? 1.0 : static_cast<double>(rel) / static_cast<double>(rr->hits.size());
      ranger = static_cast<double>(rel) / static_cast<double>(relevant);
    }
    overall.add(p1, pk, rp, ap, rk, rangep, ranger);
    per[c].add(p1, pk, rp, ap, rk, rangep, ranger);
    if (relevant >= o.k) large.add(p1, pk, rp, ap, rk, rangep, ranger);
    return Status::OK();
  };

  if (o.query_files.empty()) {
    std::vector<Query> queries;
    for (ClipId id : stored_queries) {
      Query q;
      q.in.id = id;
      q.cls = cls[id];
      if (!o.across.empty()) q.condition = st.clips.at(id).tags.at(o.across);
      q.relevant = relevant_for(q.cls, o.across.empty() ? nullptr : &q.condition, true);
      q.seq = st.seqs.view(st.seq_of(id));
      if (q.relevant > 0) queries.push_back(std::move(q));  // only queries with a relevant clip (and sampled)
    }
    if (queries.empty())
      return Status::FailedPrecondition("no query has a relevant clip" +
                                        (o.across.empty() ? std::string() : " of another " + o.across));
    if (o.sample && o.sample < queries.size()) {
      std::vector<std::size_t> order(queries.size());
      std::iota(order.begin(), order.end(), std::size_t{0});
      SeededRng rng(o.seed);
      seeded_shuffle(order.begin(), order.end(), rng);
      order.resize(o.sample);
      std::sort(order.begin(), order.end());
      std::vector<Query> drawn;
      for (std::size_t i : order) drawn.push_back(std::move(queries[i]));
      queries = std::move(drawn);
    }
    for (const Query& q : queries) MOCAPDB_RETURN_IF_ERROR(score(q));
  } else {
    // Each file is read, labelled and scored in turn (memory does not grow
    // with the number of files); a sample takes the files in a seeded order
    // until that many were scored.
    auto ctx = make_prepare_context(o.query_import, st.model->spec().features.fps, st.model);
    if (!ctx.ok()) return ctx.status();
    std::vector<std::size_t> order(o.query_files.size());
    std::iota(order.begin(), order.end(), std::size_t{0});
    SeededRng rng(o.seed);
    if (o.sample) seeded_shuffle(order.begin(), order.end(), rng);
    for (std::size_t i : order) {
      if (o.sample && overall.s.queries == o.sample) break;
      const auto& file = o.query_files[i];
      auto prepared = prepare_clip(file, *ctx);
      if (!prepared.ok()) {
        report.failures.push_back({file.string(), prepared.status().message()});
        continue;
      }
      Query q;
      q.in.file = file;
      q.in.asf = o.query_import.asf;
      q.in.mapping_file = o.query_import.mapping_file;
      q.cls = tag_class(prepared->info.tags, keys);
      bool usable = !q.cls.empty();
      if (usable && !o.across.empty()) {
        auto a = prepared->info.tags.find(o.across);
        usable = a != prepared->info.tags.end();
        if (usable) q.condition = a->second;
      }
      if (usable) q.relevant = relevant_for(q.cls, o.across.empty() ? nullptr : &q.condition, false);
      if (!usable || q.relevant == 0) {
        ++report.skipped_queries;
        continue;
      }
      const Embedded& e = *prepared->embedded;
      q.seq = distance::SeqView{e.values.data(), e.frames, e.dims};
      q.file = EmbeddedQuery{q.seq, e.residual_mean};
      q.position = i;
      MOCAPDB_RETURN_IF_ERROR(score(q));
    }
    if (overall.s.queries == 0 && report.skipped_queries == 0 && !report.failures.empty())
      return Status::InvalidArgument("every query file failed (" + std::to_string(report.failures.size()) +
                                     "); the first: " + report.failures.front().error);
    if (overall.s.queries == 0)
      return Status::FailedPrecondition(
          "no query file has the tag '" + o.tag + "'" + (o.across.empty() ? "" : " and the tag '" + o.across + "'") +
          " and a relevant stored clip (" + std::to_string(report.skipped_queries) + " of " +
          std::to_string(o.query_files.size()) + " without, " + std::to_string(report.failures.size()) +
          " failed); label the files as import does (eval --tags-from-name, --manifest or --query-tag)");
    // Misses in the order the files were given (a sample visits them shuffled).
    std::vector<std::size_t> by_position(report.misses.size());
    std::iota(by_position.begin(), by_position.end(), std::size_t{0});
    std::sort(by_position.begin(), by_position.end(),
              [&](std::size_t a, std::size_t b) { return miss_positions[a] < miss_positions[b]; });
    std::vector<EvalMiss> sorted;
    for (std::size_t m : by_position) sorted.push_back(std::move(report.misses[m]));
    report.misses = std::move(sorted);
  }
  report.overall = overall.mean();
  report.overall_large_classes = large.mean();
  for (const auto& [c, a] : per) report.per_class[c] = a.mean();
  if (!times.empty()) {
    report.mean_query_seconds = std::accumulate(times.begin(), times.end(), 0.0) / static_cast<double>(times.size());
    std::sort(times.begin(), times.end());
    report.p95_query_seconds = times[static_cast<std::size_t>(0.95 * static_cast<double>(times.size() - 1))];
    report.mean_distances_computed = distances / static_cast<double>(times.size());
    report.recall_vs_exact = recall_vs_exact / static_cast<double>(times.size());
    if (report.path.empty() && report.fallbacks > 0) report.path = "exact_scan";
  }
  return report;
}

}  // namespace mocapdb::db
