// query and eval.
#include <cstdio>
#include <fstream>
#include <iostream>

#include "cli.h"
#include "engine/skeleton/canonical.h"

namespace mocapdb::cli {
namespace {

struct QueryArgs {
  std::string db;
  std::vector<std::string> files;
  std::vector<ClipId> ids;
  std::string ids_from;
  std::size_t k = 0;
  double range = -1;
  std::vector<std::string> tags, not_tags;
  std::string asf;
  std::optional<std::string> mapping;
  bool exact = false, include_self = false, json_out = false;
  std::uint32_t matches_per_clip = 0;  // 0: not given
  std::optional<double> from_seconds, to_seconds;  // the queries' stretch
  QueryParams params;
};

std::vector<QueryInput> collect_queries(const QueryArgs& a) {
  std::vector<QueryInput> qs;
  for (const auto& f : a.files) {
    QueryInput q;
    q.file = f;
    if (!a.asf.empty()) q.asf = a.asf;
    if (a.mapping) q.mapping_file = *a.mapping;
    q.from_seconds = a.from_seconds;
    q.to_seconds = a.to_seconds;
    qs.push_back(q);
  }
  std::vector<ClipId> ids = a.ids;
  if (!a.ids_from.empty()) {
    std::error_code ec;
    if (std::filesystem::is_directory(a.ids_from, ec)) throw CommandError{a.ids_from + ": is a folder, not a list of ids"};
    std::ifstream in(a.ids_from);
    if (!in) throw CommandError{a.ids_from + ": cannot open"};
    std::string line;
    std::size_t n = 0;
    while (std::getline(in, line)) {
      ++n;
      if (line.empty() || line[0] == '#') continue;
      try {
        std::size_t used = 0;
        const std::size_t first = line.find_first_not_of(" \t");
        if (first == std::string::npos || line[first] < '0' || line[first] > '9') throw 0;  // stoull takes "-3"
        ids.push_back(std::stoull(line, &used));
        if (used != line.size() && line.find_first_not_of(" \t\r", used) != std::string::npos) throw 0;
      } catch (...) {
        throw CommandError{a.ids_from + ":" + std::to_string(n) + ": not a clip id", 2};
      }
    }
  }
  for (ClipId id : ids) {
    QueryInput q;
    q.id = id;
    q.from_seconds = a.from_seconds;
    q.to_seconds = a.to_seconds;
    qs.push_back(q);
  }
  return qs;
}

json query_json(const QueryInput& q) {
  json j = q.id ? json{{"id", *q.id}} : json{{"file", q.file.string()}};
  if (q.from_seconds) j["from"] = *q.from_seconds;
  if (q.to_seconds) j["to"] = *q.to_seconds;
  return j;
}

void cmd_query(QueryArgs& a) {
  if ((a.k == 0) == (a.range < 0)) throw CommandError{"give exactly one of --k K or --range EPS", 2};
  if (a.from_seconds && a.to_seconds && !(*a.from_seconds < *a.to_seconds))
    throw CommandError{"--from must come before --to", 2};
  if (a.params.hub_weight > 0 && a.range >= 0)
    throw CommandError{"--hub-weight applies to k-NN queries (--k), not --range", 2};
  if (a.params.hub_weight > 0 && a.params.subsequence)
    throw CommandError{"--hub-weight does not apply to --subsequence queries", 2};
  if (a.matches_per_clip != 0 && !a.params.subsequence)
    throw CommandError{"--matches-per-clip applies to --subsequence queries", 2};
  if (a.matches_per_clip != 0) a.params.matches_per_clip = a.matches_per_clip;
  if (a.mapping) {
    if (a.files.empty())
      throw CommandError{"--mapping applies to query files (a stored clip keeps the mapping it was imported with)", 2};
    if (a.mapping->empty()) throw CommandError{"--mapping needs a file", 2};
    // Read once here: a bad file fails the command once, not every query.
    if (auto m = skeleton::load_mapping_file(*a.mapping); !m.ok()) throw CommandError{m.status().ToString()};
  }
  auto queries = collect_queries(a);
  if (queries.empty()) throw CommandError{"no queries: give files, --id or --ids-from", 2};
  Options o;
  o.read_only = true;
  o.create_if_missing = false;
  if (a.exact && a.params.mode != "auto" && a.params.mode != "exact")
    throw CommandError{"--exact and --mode " + a.params.mode + " contradict each other", 2};
  a.params.tag_filter = parse_tags(a.tags);
  a.params.tag_exclude = parse_tag_list(a.not_tags);
  for (const auto& [k, v] : a.params.tag_exclude)
    if (auto it = a.params.tag_filter.find(k); it != a.params.tag_filter.end() && it->second == v)
      throw CommandError{"--tag " + k + "=" + v + " and --not-tag " + k + "=" + v + " contradict each other", 2};
  auto db = open_or_fail(a.db, o);
  a.params.include_self = a.include_self;
  if (a.exact) a.params.mode = "exact";
  int failures = 0;
  for (const auto& q : queries) {
    auto r = a.k ? db->knn(q, a.k, a.params) : db->range(q, a.range, a.params);
    if (!r.ok()) {
      ++failures;
      if (a.json_out)
        std::cout << json{{"query", query_json(q)}, {"error", r.status().ToString()}}.dump(-1, ' ', false, kJsonReplace) << "\n";
      else
        std::fprintf(stderr, "mocapdb: query %s: %s\n", query_json(q).dump(-1, ' ', false, kJsonReplace).c_str(), r.status().ToString().c_str());
      continue;
    }
    if (a.json_out) {
      json hits = json::array();
      for (const auto& h : r->hits) hits.push_back(to_json(h));
      std::cout << json{{"query", query_json(q)}, {"hits", hits}, {"stats", to_json(r->stats)}}.dump(-1, ' ', false, kJsonReplace) << "\n";
      continue;
    }
    const bool hubs = r->stats.hub_weight > 0;
    const std::string path =
        r->stats.fallback == "answer_check" ? r->stats.path + " (the index's bounds failed on this query's answers)"
        : r->stats.fallback == "query_length"
            ? r->stats.path + " (a query length the index's slack was not calibrated on)"
        : r->stats.fallback == "tag_filter" ? r->stats.path + " (the tag filter keeps too few clips for the index)"
                                            : r->stats.path;
    char used[64] = "";
    if (r->stats.query_from_seconds >= 0)
      std::snprintf(used, sizeof used, ", stretch %.2f-%.2f s", r->stats.query_from_seconds, r->stats.query_to_seconds);
    std::printf("query %s: %zu hits (%s, %llu distances, %.2f ms%s%s)\n", query_json(q).dump(-1, ' ', false, kJsonReplace).c_str(), r->hits.size(),
                path.c_str(), static_cast<unsigned long long>(r->stats.distances_computed),
                r->stats.seconds_total * 1e3, used,
                hubs ? (", ranked by score, hub weight " + std::to_string(r->stats.hub_weight).substr(0, 4)).c_str() : "");
    for (const auto& h : r->hits) {
      std::string tags;
      for (const auto& [k, v] : h.tags) tags += (tags.empty() ? "" : " ") + k + "=" + v;
      if (h.match_begin_seconds >= 0)
        std::printf("  %6llu  %10.4f  %-40s %7.2f-%.2f s%s  %s\n", static_cast<unsigned long long>(h.id), h.distance,
                    h.name.c_str(), h.match_begin_seconds, h.match_end_seconds,
                    h.match_offset_known ? "" : " (from the trimmed start)", tags.c_str());
      else if (hubs)
        std::printf("  %6llu  %10.4f  score %10.4f  %-40s %s\n", static_cast<unsigned long long>(h.id), h.distance,
                    h.score, h.name.c_str(), tags.c_str());
      else
        std::printf("  %6llu  %10.4f  %-40s %s\n", static_cast<unsigned long long>(h.id), h.distance, h.name.c_str(),
                    tags.c_str());
    }
  }
  if (failures) throw CommandError{std::to_string(failures) + " of " + std::to_string(queries.size()) + " queries failed"};
}

struct EvalArgs {
  std::string db;
  EvalOptions opts;
  std::vector<std::string> query_inputs, query_tags;
  std::string queries_from, name_pattern, manifest, asf;
  std::optional<std::string> mapping;
  bool exact = false, json_out = false, per_class = false, misses = false;
};

void cmd_eval(EvalArgs& a) {
  Options o;
  o.read_only = true;
  o.create_if_missing = false;
  if (a.exact && a.opts.params.mode != "auto" && a.opts.params.mode != "exact")
    throw CommandError{"--exact and --mode " + a.opts.params.mode + " contradict each other", 2};
  auto db = open_or_fail(a.db, o);
  if (a.exact) a.opts.params.mode = "exact";
  if (!a.queries_from.empty()) {  // one path per line ('#' comments), after --queries
    std::ifstream in(a.queries_from);
    if (!in) throw CommandError{a.queries_from + ": cannot open"};
    for (std::string line; std::getline(in, line);) {
      while (!line.empty() && (line.back() == '\r' || line.back() == ' ' || line.back() == '\t')) line.pop_back();
      if (!line.empty() && line[0] != '#') a.query_inputs.push_back(line);
    }
    if (a.query_inputs.empty()) throw CommandError{a.queries_from + ": no query files listed"};
  }
  const bool held_out = !a.query_inputs.empty();
  if (!held_out && (!a.query_tags.empty() || !a.name_pattern.empty() || !a.manifest.empty() || !a.asf.empty() ||
                    a.mapping))
    throw CommandError{"--query-tag, --tags-from-name, --manifest, --asf and --mapping label and read --queries (or "
                       "--queries-from) files", 2};
  if (held_out) {
    a.opts.query_files = expand_inputs(a.query_inputs);
    if (a.opts.query_files.empty()) throw CommandError{"--queries: no .bvh or .amc files in the given inputs"};
    TagRules& rules = a.opts.query_import.tags;
    rules.fixed = parse_tags(a.query_tags);
    if (!a.name_pattern.empty()) rules.name_pattern = preset_pattern(a.name_pattern);
    if (!a.manifest.empty()) rules.manifest = a.manifest;
    if (!a.asf.empty()) a.opts.query_import.asf = a.asf;
    if (a.mapping) {
      if (a.mapping->empty()) throw CommandError{"--mapping needs a file", 2};
      a.opts.query_import.mapping_file = *a.mapping;
    }
  }
  a.opts.cancel = &interrupt_flag();
  auto r = take(db->evaluate(a.opts), "eval");
  note_late_interrupt("eval");
  for (const auto& f : r.failures) std::fprintf(stderr, "query file failed: %s\n", f.error.c_str());
  if (a.json_out) {
    json classes = json::object();
    for (const auto& [name, s] : r.per_class) classes[name] = to_json(s);
    json out{{"tag", a.opts.tag},
                      {"across", a.opts.across},
                      {"k", a.opts.k},
                      {"subsequence", a.opts.params.subsequence},
                      {"path", r.path},
                      {"overall", to_json(r.overall)},
                      {"overall_large_classes", to_json(r.overall_large_classes)},
                      {"per_class", classes},
                      {"mean_query_seconds", r.mean_query_seconds},
                      {"p95_query_seconds", r.p95_query_seconds},
                      {"mean_distances_computed", r.mean_distances_computed},
                      {"recall_vs_exact", r.recall_vs_exact},
                      {"fallbacks", r.fallbacks},
                      {"hub_weight", r.hub_weight}};
    if (a.misses) {
      json misses = json::array();
      for (const auto& m : r.misses)
        misses.push_back({{"query", query_json(m.query)},
                          {"class", m.query_class},
                          {"answer", m.answer},
                          {"answer_name", m.answer_name},
                          {"answer_class", m.answer_class},
                          {"distance", m.distance}});
      out["misses"] = misses;
    }
    if (held_out) {
      json fails = json::array();
      for (const auto& f : r.failures) fails.push_back({{"file", f.file}, {"error", f.error}});
      out["query_files"] = a.opts.query_files.size();
      out["skipped_queries"] = r.skipped_queries;
      out["failures"] = fails;
    }
    std::cout << out.dump(-1, ' ', false, kJsonReplace) << "\n";
    return;
  }
  auto line = [&](const std::string& name, const EvalClassScores& s) {
    std::printf("%-28s %5zu  %6.3f %6.3f %6.3f %6.3f %6.3f", name.c_str(), s.queries, s.precision_at_1,
                s.precision_at_k, s.r_precision, s.mean_average_precision, s.recall_at_k);
    if (a.opts.range > 0) std::printf("  %6.3f %6.3f", s.range_precision, s.range_recall);
    std::printf("\n");
  };
  if (held_out)
    std::printf("held-out queries: %zu files%s, %zu evaluated, %zu skipped (no value of the tag, or no relevant stored "
                "clip), %zu failed\n",
                a.opts.query_files.size(), a.opts.sample ? " (a sample: counts are of the files visited)" : "",
                r.overall.queries, r.skipped_queries, r.failures.size());
  if (!a.opts.across.empty()) std::printf("across %s: each query against the other values only\n", a.opts.across.c_str());
  std::printf("%-28s %5s  %6s %6s %6s %6s %6s\n", a.opts.tag.c_str(), "n", "P@1", "P@k", "R-P", "mAP", "R@k");
  if (a.per_class)
    for (const auto& [name, s] : r.per_class) line(name, s);
  line("overall", r.overall);
  line("overall (class >= k others)", r.overall_large_classes);
  std::printf("path %s: %.3f ms/query mean, %.3f ms p95, %.1f distances/query, recall vs exact %.4f, hub weight %g%s\n",
              r.path.c_str(), r.mean_query_seconds * 1e3, r.p95_query_seconds * 1e3, r.mean_distances_computed,
              r.recall_vs_exact, r.hub_weight,
              r.fallbacks ? (", " + std::to_string(r.fallbacks) + " answered by the exact scan (their length, the tag filter, or the index's check of its answers)").c_str()
                          : "");
  if (a.misses) {
    std::printf("%zu queries whose first answer is of another class:\n", r.misses.size());
    for (const auto& m : r.misses) {
      const std::string query = m.query.id ? std::to_string(*m.query.id) : m.query.file.string();
      if (m.answer_name.empty() && m.answer == 0)
        std::printf("  %s (%s) -> no answer\n", query.c_str(), m.query_class.c_str());
      else
        std::printf("  %s (%s) -> %llu %s (%s) at %.4f\n", query.c_str(), m.query_class.c_str(),
                    static_cast<unsigned long long>(m.answer), m.answer_name.c_str(),
                    m.answer_class.empty() ? "no class" : m.answer_class.c_str(), m.distance);
    }
  }
}

void add_query_params(CLI::App* c, QueryParams& p) {
  c->add_option("--distance", p.distance, "dtw | erp | twed | euclidean (default: the database's)")
      ->check(CLI::IsMember({"dtw", "erp", "twed", "euclidean"}));
  c->add_option("--band", p.band, "DTW band fraction (default: the database's)")->check(number_in(0, 1));
  c->add_option("--erp-weight", p.erp_weight,
                "weight of DTW's ERP term (0 = plain DTW; default: the database's; another than the index's scans)")
      ->check(number_in(0, 1e6));
  c->add_option("--mode", p.mode, "auto | exact | naive | one_way | dri")
      ->check(CLI::IsMember({"auto", "exact", "naive", "one_way", "dri"}))
      ->capture_default_str();
  c->add_option("--slack", p.slack, "DTW reference-bound slack in [0, 1), relative (default: calibrated)")
      ->check(number_in(0, 1, true));
  c->add_option("--hub-weight", p.hub_weight,
                "k-NN hub reduction: rank by distance - w * the clip's neighbourhood radius (0 = plain distance; "
                "default: the index's)")
      ->check(number_in(0, 1, true));
  c->add_option("--threads", p.threads,
                 "cores per query (0 = the database's setting: all cores; answers are the same for any value)")
      ->transform(whole_number(0, 256))
      ->capture_default_str();
}

}  // namespace

void add_query_commands(CLI::App& app) {
  auto a = std::make_shared<QueryArgs>();
  auto* q = app.add_subcommand("query", "k-NN or range queries by example (files or stored clip ids)");
  q->add_option("db", a->db)->required();
  q->add_option("files", a->files, "query motion files (not stored)");
  q->add_option("--id", a->ids, "stored clip ids (repeatable)")->transform(whole_number(1));
  q->add_option("--ids-from", a->ids_from, "file with one clip id per line");
  q->add_option("--k", a->k, "k nearest neighbours")->transform(whole_number(1));
  q->add_option("--range", a->range, "all clips within this distance")->check(non_negative_number());
  q->add_option("--tag", a->tags, "key=value filter (repeatable)");
  q->add_option("--not-tag", a->not_tags, "key=value: never a clip with this tag (repeatable)");
  q->add_option("--asf", a->asf, "ASF for .amc query files");
  q->add_option("--mapping", a->mapping,
                "JSON joint mapping canonical -> source name for the query files (as import --mapping)");
  q->add_flag("--exact", a->exact, "exact scan (the oracle), same as --mode exact");
  q->add_flag("--include-self", a->include_self, "a query by id may return itself");
  q->add_flag("--json", a->json_out, "one JSON object per query: {query, hits, stats}");
  q->add_flag("--subsequence", a->params.subsequence,
              "find where inside each stored clip the query's motion occurs (subsequence DTW, an exact scan; "
              "each hit gives the matched seconds)");
  q->add_option("--matches-per-clip", a->matches_per_clip,
                "with --subsequence: up to N non-overlapping matches per clip (default 1)")
      ->transform(whole_number(1, 1000000));
  const CLI::Validator seconds(
      [](std::string& text) {
        double x = -1;
        return CLI::detail::lexical_cast(text, x) && x >= 0 && x <= kMaxStretchSeconds
                   ? std::string()
                   : "seconds must be a number in [0, 1e9], got " + text;
      },
      "SECONDS");
  q->add_option("--from", a->from_seconds,
                "search with the queries' stretch from this second on (of the clip or file; as hits' match seconds)")
      ->check(seconds);
  q->add_option("--to", a->to_seconds, "search with the queries' stretch up to this second")->check(seconds);
  add_query_params(q, a->params);
  q->callback([a] { cmd_query(*a); });

  auto e = std::make_shared<EvalArgs>();
  auto* ev = app.add_subcommand("eval", "Retrieval quality against a class tag (leave-one-out, or held-out --queries files)");
  ev->add_option("db", e->db)->required();
  ev->add_option("--tag", e->opts.tag, "relevance = same value of this tag (a,b = both)")->capture_default_str();
  ev->add_option("--across", e->opts.across,
                 "rank each query only against clips whose value of this tag differs from its own (e.g. style)");
  ev->add_option("--k", e->opts.k)->transform(whole_number(1))->capture_default_str();
  ev->add_option("--range", e->opts.range, "also evaluate range queries of this radius")
      ->check(CLI::Validator(
          [](std::string& text) {
            double x = 0;
            if (CLI::detail::lexical_cast(text, x) && std::isfinite(x) && x > 0) return std::string();
            return "a radius above 0 expected, got " + text;
          },
          "X"));
  ev->add_option("--sample", e->opts.sample, "evaluate a seeded sample of N queries (0 = all)")->transform(whole_number(0));
  ev->add_option("--seed", e->opts.seed)->transform(whole_number(0))->capture_default_str();
  ev->add_option("--queries", e->query_inputs,
                 "held-out query files or folders (never stored) instead of leave-one-out; relevant = every "
                 "stored clip of the file's class");
  ev->add_option("--queries-from", e->queries_from, "file with one --queries path per line ('#' comments)");
  ev->add_option("--query-tag", e->query_tags, "key=value on every --queries file (repeatable)");
  ev->add_option("--tags-from-name", e->name_pattern,
                 "label --queries files by their file stem, as import does (pattern or preset: bandai, cmu)");
  ev->add_option("--manifest", e->manifest, "label --queries files from a CSV, as import does");
  ev->add_option("--asf", e->asf, "ASF for .amc --queries files");
  ev->add_option("--mapping", e->mapping, "JSON joint mapping for --queries files (as import --mapping)");
  ev->add_flag("--exact", e->exact);
  ev->add_flag("--subsequence", e->opts.params.subsequence,
              "evaluate subsequence queries (query --subsequence): clips ranked by their best match");
  ev->add_flag("--per-class", e->per_class, "print every class");
  ev->add_flag("--misses", e->misses,
               "list every query whose first answer is of another class (with --json: a \"misses\" array)");
  ev->add_flag("--json", e->json_out);
  add_query_params(ev, e->opts.params);
  ev->callback([e] { cmd_eval(*e); });
}

}  // namespace mocapdb::cli
