// bench import | bench query: named workloads that print their configuration
// and seeds first, then results as ratios against a baseline measured in the
// same run (db_bench style).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <random>
#include <set>
#include <tuple>

#include "cli.h"
#include "engine/core/portable_random.h"

namespace mocapdb::cli {
namespace {

double now_seconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  std::size_t i = static_cast<std::size_t>(p * static_cast<double>(v.size() - 1) + 0.5);
  return v[std::min(i, v.size() - 1)];
}

struct BenchImportArgs {
  std::vector<std::string> inputs;
  std::string db = "/tmp/mocapdb-bench-import.mocapdb";
  int jobs = 0;
};

void cmd_bench_import(const BenchImportArgs& a) {
  auto files = expand_inputs(a.inputs);
  std::uint64_t text_bytes = 0;
  for (const auto& f : files) text_bytes += std::filesystem::file_size(f);
  std::printf("bench import: %zu files, %.1f MB of text, jobs %d, db %s\n", files.size(), text_bytes / 1e6, a.jobs,
              a.db.c_str());
  // Baseline in the same run: reading the bytes only (page cache warm after this).
  double t0 = now_seconds();
  std::uint64_t checksum = 0;
  std::vector<char> buf(1 << 20);
  for (const auto& f : files) {
    std::ifstream in(f, std::ios::binary);
    while (in.read(buf.data(), static_cast<std::streamsize>(buf.size())) || in.gcount() > 0) {
      checksum += static_cast<unsigned char>(buf[0]);
      if (!in) break;
    }
  }
  double read_s = now_seconds() - t0;
  std::filesystem::remove(a.db);
  std::filesystem::remove(a.db + "-lock");
  Options o;
  o.no_sync = false;
  auto db = open_or_fail(a.db, o);
  ImportOptions opts;
  opts.jobs = a.jobs;
  opts.tags.name_pattern = "dataset-{dataset}_{content}_{style}_{id}";
  t0 = now_seconds();
  auto r = take(db->import(files, opts), "import");
  double total_s = now_seconds() - t0;
  db.reset();
  auto db_bytes = std::filesystem::file_size(a.db);
  std::printf("read only (baseline)   %8.1f MB/s   (checksum %llu)\n", text_bytes / 1e6 / read_s,
              static_cast<unsigned long long>(checksum % 1000));
  std::printf("parse (all jobs)       %8.1f MB/s   %.2fx of read-only\n", r.bytes_parsed / 1e6 / r.seconds_parse,
              read_s / r.seconds_parse);
  std::printf("whole import           %8.1f MB/s   %8.1f clips/s   %.2f s   (%zu inserted, %zu failed)\n",
              text_bytes / 1e6 / total_s, r.inserted.size() / total_s, total_s, r.inserted.size(),
              r.failures.size());
  std::printf("database file          %8.1f MB     %.3f of the text size\n", db_bytes / 1e6,
              static_cast<double>(db_bytes) / static_cast<double>(text_bytes));
}

struct BenchQueryArgs {
  std::string db;
  std::size_t queries = 200, k = 10;
  double range = -1;  // >= 0: range queries at this radius instead of k-NN
  std::uint64_t seed = 7;
  std::string distance;
  int threads = 0;
  double hub_weight = -1;  // every mode's QueryParams::hub_weight (< 0: the index's default)
  bool kernel = true;      // the DTW kernel section after the table
  std::vector<std::string> tags, not_tags;  // every mode's tag filter (QueryParams::tag_filter / tag_exclude)
  std::vector<std::string> modes{"naive", "exact", "one_way", "dri"};
};

struct ModeResult {
  std::string mode;  // as given: a search mode, optionally ":threads" (e.g. dri:1)
  std::string search_mode;
  int threads = 0;   // 0: --threads
  std::vector<double> latency;
  double distances = 0, recall = 0, by_sets = 0, by_bounds = 0, hits = 0;
  std::size_t fallbacks = 0;  // mode auto: queries the exact scan answered (QueryStats::fallback)
};

// The database opened read-only for a bench, its clips, and a seeded sample
// of `queries` of their ids.
struct BenchDb {
  std::unique_ptr<Database> db;
  std::vector<ClipInfo> clips;
  std::vector<ClipId> ids;
};
BenchDb open_bench_db(const std::string& file, int threads, std::size_t queries, std::uint64_t seed) {
  Options o;
  o.read_only = true;
  o.create_if_missing = false;
  o.threads = threads;
  BenchDb b;
  b.db = open_or_fail(file, o);
  b.clips = take(b.db->clips(), "clips");
  if (b.clips.empty()) throw CommandError{"empty database"};
  SeededRng rng(seed);
  for (const auto& c : b.clips) b.ids.push_back(c.id);
  seeded_shuffle(b.ids.begin(), b.ids.end(), rng);
  b.ids.resize(std::min(queries, b.ids.size()));
  return b;
}

void cmd_bench_query(const BenchQueryArgs& a) {
  BenchDb opened = open_bench_db(a.db, a.threads, a.queries, a.seed);
  auto& db = opened.db;
  const auto& clips = opened.clips;
  const auto& ids = opened.ids;
  auto stats = take(db->stats(), "stats");
  const bool range = a.range >= 0;
  const auto filter = parse_tags(a.tags);
  const auto exclude = parse_tag_list(a.not_tags);
  char workload[64];
  if (range)
    std::snprintf(workload, sizeof workload, "range eps=%g", a.range);
  else
    std::snprintf(workload, sizeof workload, "k-NN k=%zu", a.k);
  std::printf("bench query: %s, %llu clips, %zu queries (seed %llu), %s, distance %s, index v%u (%u refs), "
              "threads %s, hub weight %s\n",
              a.db.c_str(), static_cast<unsigned long long>(clips.size()), ids.size(),
              static_cast<unsigned long long>(a.seed), workload, a.distance.empty() || a.distance == stats.distance ? distance_label(stats).c_str() : a.distance.c_str(),
              stats.index_version, stats.references, a.threads > 0 ? std::to_string(a.threads).c_str() : "all",
              a.hub_weight < 0 ? "the index's" : std::to_string(a.hub_weight).c_str());
  if (!a.tags.empty() || !a.not_tags.empty()) {
    std::string text;
    for (const auto& t : a.tags) text += " --tag " + t;
    for (const auto& t : a.not_tags) text += " --not-tag " + t;
    std::printf("filter:%s\n", text.c_str());
  }
  // Modes are interleaved per query (in an order that rotates with the
  // query) so that load from other processes falls on every mode alike.
  std::vector<ModeResult> results;
  for (const auto& mode : a.modes) {
    ModeResult m;
    m.mode = mode;
    m.search_mode = mode.substr(0, mode.find(':'));
    if (mode.find(':') != std::string::npos) {
      try {
        m.threads = std::stoi(mode.substr(mode.find(':') + 1));
      } catch (const std::exception&) {
        m.threads = -1;
      }
      if (m.threads < 1) throw CommandError{"mode " + mode + ": threads after ':' must be a number >= 1", 2};
    }
    if ((m.search_mode == "dri" || m.search_mode == "one_way") && stats.index_version == 0) continue;
    results.push_back(std::move(m));
  }
  if (results.empty()) throw CommandError{"no mode to run"};
  std::vector<std::vector<std::vector<ClipId>>> answers(results.size(), std::vector<std::vector<ClipId>>(ids.size()));
  for (std::size_t i = 0; i < ids.size(); ++i) {
    for (std::size_t r = 0; r < results.size(); ++r) {
      const std::size_t mi = (i + r) % results.size();
      ModeResult& m = results[mi];
      QueryParams p;
      p.mode = m.search_mode;
      p.threads = m.threads;
      p.distance = a.distance;
      p.hub_weight = a.hub_weight;
      p.tag_filter = filter;
      p.tag_exclude = exclude;
      QueryInput q;
      q.id = ids[i];
      double t0 = now_seconds();
      auto res = take(range ? db->range(q, a.range, p) : db->knn(q, a.k, p), "query " + m.mode);
      m.latency.push_back(now_seconds() - t0);
      m.hits += static_cast<double>(res.hits.size());
      m.distances += static_cast<double>(res.stats.distances_computed + res.stats.reference_distances);
      m.by_sets += static_cast<double>(res.stats.dropped_by_sets);
      m.by_bounds += static_cast<double>(res.stats.dropped_by_lower_bound);
      m.fallbacks += !res.stats.fallback.empty();
      for (const auto& h : res.hits) answers[mi][i].push_back(h.id);
    }
  }
  // Recall against the exact scan (the naive scan is exact by construction).
  std::size_t exact_at = results.size();
  for (std::size_t r = 0; r < results.size(); ++r)
    if (results[r].mode == "exact" || (exact_at == results.size() && results[r].mode == "naive")) exact_at = r;
  for (std::size_t r = 0; r < results.size(); ++r) {
    ModeResult& m = results[r];
    std::size_t judged = 0;  // queries with an answer to recall (a range query may have none)
    for (std::size_t i = 0; i < ids.size() && exact_at < results.size(); ++i) {
      const auto& truth = answers[exact_at][i];
      if (truth.empty()) continue;
      ++judged;
      std::set<ClipId> t(truth.begin(), truth.end());
      std::size_t same = 0;
      for (ClipId g : answers[r][i]) same += t.count(g);
      m.recall += static_cast<double>(same) / static_cast<double>(truth.size());
    }
    const double n = static_cast<double>(ids.size());
    m.distances /= n;
    m.by_sets /= n;
    m.by_bounds /= n;
    m.hits /= n;
    m.recall = exact_at < results.size() && judged > 0 ? m.recall / static_cast<double>(judged) : std::nan("");
  }
  auto quantile_of = [&](const char* mode, double p) {
    for (auto& m : results)
      if (m.mode == mode) return percentile(m.latency, p);
    return 0.0;
  };
  const double naive_p50 = quantile_of("naive", 0.5), exact_p50 = quantile_of("exact", 0.5),
               one_way_p50 = quantile_of("one_way", 0.5), exact_p95 = quantile_of("exact", 0.95);
  // "-" where the baseline mode did not run.
  auto ratio = [](double base, double t) {
    char buf[32];
    if (base > 0 && t > 0)
      std::snprintf(buf, sizeof buf, "%.2fx", base / t);
    else
      std::snprintf(buf, sizeof buf, "-");
    return std::string(buf);
  };
  std::printf("%-8s %10s %10s %12s %9s %9s %9s %9s %11s %9s %9s %8s %9s\n", "mode", "p50 ms", "p95 ms", "dist/query",
              "% of db", "vs naive", "vs exact", "vs 1-way", "p95 vs ex", "by sets", "by LB", "recall", "hits");
  for (auto& m : results) {
    const double p50 = percentile(m.latency, 0.5), p95 = percentile(m.latency, 0.95);
    std::printf("%-8s %10.3f %10.3f %12.1f %8.2f%% %9s %9s %9s %11s %9.1f %9.1f %8.4f %9.1f\n", m.mode.c_str(),
                p50 * 1e3, p95 * 1e3, m.distances, 100.0 * m.distances / static_cast<double>(clips.size()),
                ratio(naive_p50, p50).c_str(), ratio(exact_p50, p50).c_str(), ratio(one_way_p50, p50).c_str(),
                ratio(exact_p95, p95).c_str(), m.by_sets, m.by_bounds, m.recall, m.hits);
  }
  for (const auto& m : results)
    if (m.fallbacks > 0)
      std::printf("%s: %zu of %zu queries answered by the exact scan (their length, the tag filter, or the index's check of its answers)\n",
                  m.mode.c_str(), m.fallbacks, ids.size());
  if (a.kernel) {
    db.reset();  // the kernel section opens the file's storage itself
    bench_dtw_kernel(a.db, ids);
  }
}

struct BenchSubsequenceArgs {
  std::string db;
  std::vector<std::string> query_files;  // held-out queries instead of stored clips
  std::size_t queries = 100, k = 10;
  std::uint32_t matches_per_clip = 1;
  std::uint64_t seed = 7;
  int threads = 0;
  bool kernel = true;
};

// Subsequence k-NN by stored clips or held-out files: the scan (bounds +
// abandoning) against the naive scan (every DP in full), interleaved per
// query; latency = the search (a file's reading and embedding excluded).
void cmd_bench_subsequence(const BenchSubsequenceArgs& a) {
  BenchDb opened = open_bench_db(a.db, a.threads, a.queries, a.seed);
  auto& db = opened.db;
  const auto& clips = opened.clips;
  const auto& ids = opened.ids;
  std::vector<QueryInput> inputs;
  if (!a.query_files.empty()) {
    std::vector<std::filesystem::path> files = expand_inputs(a.query_files);
    if (files.empty()) throw CommandError{"--query-files: no .bvh or .amc files in the given inputs"};
    SeededRng rng(a.seed);
    seeded_shuffle(files.begin(), files.end(), rng);
    files.resize(std::min(a.queries, files.size()));
    for (const auto& f : files) {
      QueryInput q;
      q.file = f;
      inputs.push_back(std::move(q));
    }
  } else {
    for (ClipId id : ids) {
      QueryInput q;
      q.id = id;
      inputs.push_back(std::move(q));
    }
  }
  std::printf("bench subsequence: %s, %llu clips, %zu %s (seed %llu), k-NN k=%zu, %u matches per clip, threads %s\n",
              a.db.c_str(), static_cast<unsigned long long>(clips.size()), inputs.size(),
              a.query_files.empty() ? "stored clips as queries" : "held-out files as queries",
              static_cast<unsigned long long>(a.seed), a.k, a.matches_per_clip,
              a.threads > 0 ? std::to_string(a.threads).c_str() : "all");
  struct Mode {
    std::string name;
    std::vector<double> latency;
    double computed = 0, pruned = 0, abandoned = 0;
  };
  std::vector<Mode> modes{{"naive", {}, 0, 0, 0}, {"exact", {}, 0, 0, 0}};
  std::size_t same = 0;
  for (std::size_t i = 0; i < inputs.size(); ++i) {
    std::vector<std::vector<std::tuple<ClipId, double, double, double>>> answers(modes.size());
    for (std::size_t r = 0; r < modes.size(); ++r) {
      const std::size_t mi = (i + r) % modes.size();
      QueryParams p;
      p.subsequence = true;
      p.matches_per_clip = a.matches_per_clip;
      p.mode = modes[mi].name;
      auto res = take(db->knn(inputs[i], a.k, p), "query " + modes[mi].name);
      modes[mi].latency.push_back(res.stats.seconds_search);
      modes[mi].computed += static_cast<double>(res.stats.distances_computed);
      modes[mi].pruned += static_cast<double>(res.stats.dropped_by_lower_bound);
      modes[mi].abandoned += static_cast<double>(res.stats.distances_abandoned);
      for (const Hit& h : res.hits)
        answers[mi].emplace_back(h.id, h.distance, h.match_begin_seconds, h.match_end_seconds);
    }
    same += answers[0] == answers[1];
  }
  const double n = static_cast<double>(inputs.size()), naive_p50 = percentile(modes[0].latency, 0.5);
  std::printf("%-8s %10s %10s %10s %10s %10s %10s\n", "mode", "p50 ms", "p95 ms", "vs naive", "DPs", "by bound", "abandoned");
  for (const Mode& m : modes) {
    const double p50 = percentile(m.latency, 0.5);
    std::printf("%-8s %10.3f %10.3f %9.2fx %10.1f %10.1f %10.1f\n", m.name.c_str(), p50 * 1e3,
                percentile(m.latency, 0.95) * 1e3, p50 > 0 ? naive_p50 / p50 : 0.0, m.computed / n, m.pruned / n,
                m.abandoned / n);
  }
  std::printf("answers identical (clips, order, distances, match seconds): %zu of %zu queries\n", same,
              inputs.size());
  if (a.kernel) {
    db.reset();
    bench_subsequence_kernel(a.db, ids);
  }
}

}  // namespace

void add_bench_commands(CLI::App& app) {
  auto* bench = app.add_subcommand("bench", "Benchmarks on real data (ratios against in-run baselines)");
  bench->require_subcommand(1);
  auto ia = std::make_shared<BenchImportArgs>();
  auto* bi = bench->add_subcommand("import", "Parse and import throughput, database size vs text size");
  bi->add_option("inputs", ia->inputs)->required();
  bi->add_option("--db", ia->db, "scratch database file (overwritten)")->capture_default_str();
  bi->add_option("-j,--jobs", ia->jobs)->transform(whole_number(0, 256));
  bi->callback([ia] { cmd_bench_import(*ia); });

  auto qa = std::make_shared<BenchQueryArgs>();
  auto* bq = bench->add_subcommand("query", "k-NN or range latency, distances per query and recall: naive/exact/one_way/dri");
  bq->add_option("db", qa->db)->required();
  bq->add_option("--queries", qa->queries)->transform(whole_number(1))->capture_default_str();
  auto* k_option = bq->add_option("--k", qa->k)->transform(whole_number(1))->capture_default_str();
  bq->add_option("--range", qa->range,
                 "range queries at this radius instead of k-NN (recall against the exact scan's answers; "
                 "the hits column shows how many each query returns)")
      ->check(CLI::NonNegativeNumber)
      ->excludes(k_option);
  bq->add_option("--seed", qa->seed)->transform(whole_number(0))->capture_default_str();
  bq->add_option("--distance", qa->distance);
  bq->add_option("--modes", qa->modes,
                 "naive exact one_way dri, each optionally with :THREADS (e.g. dri:1 dri:2); ratios are "
                 "against the modes without a suffix")
      ->capture_default_str();
  bq->add_option("--threads", qa->threads, "threads per query (0 = all cores); 1 gives the per-core cost")
      ->transform(whole_number(0, 256))
      ->capture_default_str();
  bq->add_option("--hub-weight", qa->hub_weight, "k-NN hub reduction weight of every mode (< 0: the index's default)")
      ->capture_default_str();
  bq->add_option("--tag", qa->tags, "key=value: every mode's queries keep only clips with this tag (repeatable)");
  bq->add_option("--not-tag", qa->not_tags, "key=value: every mode's queries never return a clip with this tag (repeatable)");
  bq->add_flag("!--no-kernel", qa->kernel, "skip the DTW kernel section (ns per cell vs a scalar baseline)");
  bq->callback([qa] { cmd_bench_query(*qa); });

  auto sa = std::make_shared<BenchSubsequenceArgs>();
  auto* bs = bench->add_subcommand("subsequence", "Subsequence k-NN latency: the pruned scan vs the naive one, and the kernel");
  bs->add_option("db", sa->db)->required();
  bs->add_option("--queries", sa->queries, "number of queries (stored clips, or a seeded draw of --query-files)")
      ->capture_default_str();
  bs->add_option("--query-files", sa->query_files,
                 "held-out query files or folders (never stored; e.g. short clips against long takes) instead of "
                 "stored clips; the kernel section still pairs stored clips");
  bs->add_option("--k", sa->k)->transform(whole_number(1))->capture_default_str();
  bs->add_option("--matches-per-clip", sa->matches_per_clip)->transform(whole_number(1, 1000000))->capture_default_str();
  bs->add_option("--seed", sa->seed)->transform(whole_number(0))->capture_default_str();
  bs->add_option("--threads", sa->threads, "threads per query (0 = all cores)")->transform(whole_number(0, 256))->capture_default_str();
  bs->add_flag("!--no-kernel", sa->kernel, "skip the kernel section (ns per cell vs a scalar baseline)");
  bs->callback([sa] { cmd_bench_subsequence(*sa); });
  add_bench_augment_command(*bench);
}

}  // namespace mocapdb::cli
