// bench augment: a scratch database of N clips grown from a real one — its
// clips first, then augmented takes of them (engine/io/augment.h) — built and
// timed, for `bench query` at sizes the dev data does not reach. Everything is
// generated in memory and written only to the scratch database, which should
// live outside the repository (augmented Bandai clips must never be committed).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <random>
#include <thread>

#include "cli.h"
#include "engine/core/portable_random.h"
#include "engine/io/augment.h"
#include "engine/io/bvh_reader.h"
#include "engine/io/bvh_writer.h"

namespace mocapdb::cli {
namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

struct AugmentArgs {
  std::string source, target;
  std::size_t clips = 5000, inserts = 20;
  std::uint64_t seed = 1;
  int jobs = 2;
  std::string distance = "dtw";
  bool keep = false;  // reuse an existing scratch database: only the timed inserts and queries
};

struct Source {
  ClipInfo info;
  io::Motion motion;
};

// One generated clip: BVH text, the name it is inserted under, tags to copy.
struct Take {
  std::string name, text;
  const ClipInfo* from = nullptr;
  bool augmented = false;
};

// Ordinals below sources.size() are the sources themselves (in their shuffled
// order), the rest augmented takes of a random source.
Take make_take(const std::vector<Source>& sources, std::size_t ordinal, std::uint64_t seed) {
  if (ordinal < sources.size()) {
    const Source& s = sources[ordinal];
    auto text = io::write_bvh(s.motion);
    if (!text.ok()) throw CommandError{s.info.name + ": " + text.status().ToString()};
    return {s.info.name + ".bvh", std::move(*text), &s.info, false};
  }
  std::mt19937_64 rng(seed * 0x9E3779B97F4A7C15ull + ordinal);
  const Source& s = sources[uniform_below(rng, sources.size())];
  auto m = io::augment_motion(s.motion, io::AugmentOptions{}, rng());
  if (!m.ok()) throw CommandError{s.info.name + ": " + m.status().ToString()};
  auto text = io::write_bvh(*m);
  if (!text.ok()) throw CommandError{s.info.name + ": " + text.status().ToString()};
  return {s.info.name + "~aug" + std::to_string(ordinal) + ".bvh", std::move(*text), &s.info, true};
}

// Takes [first, first + count) generated on `jobs` threads.
std::vector<Take> make_takes(const std::vector<Source>& sources, std::size_t first, std::size_t count,
                             std::uint64_t seed, int jobs) {
  std::vector<Take> out(count);
  std::vector<std::thread> pool;
  std::exception_ptr failure;
  std::mutex mu;
  for (int t = 0; t < jobs; ++t)
    pool.emplace_back([&, t] {
      try {
        for (std::size_t i = static_cast<std::size_t>(t); i < count; i += static_cast<std::size_t>(jobs))
          out[i] = make_take(sources, first + i, seed);
      } catch (...) {
        std::lock_guard<std::mutex> lock(mu);
        failure = std::current_exception();
      }
    });
  for (auto& th : pool) th.join();
  if (failure) std::rethrow_exception(failure);
  return out;
}

Status insert_takes(WriteBatch& batch, const std::vector<Take>& takes) {
  for (const Take& t : takes) {
    auto id = batch.insert_bvh_text(t.text, t.name, ImportOptions{});
    if (!id.ok()) return id.status();
    for (const auto& [k, v] : t.from->tags) MOCAPDB_RETURN_IF_ERROR(batch.set_tag(*id, k, v));
    if (t.augmented) MOCAPDB_RETURN_IF_ERROR(batch.set_tag(*id, "augmented_from", std::to_string(t.from->id)));
  }
  return Status::OK();
}

std::vector<Source> load_sources(Database& db) {
  std::vector<Source> out;
  for (auto& info : take(db.clips(), "clips")) {
    if (info.format != "bvh") continue;  // ASF/AMC clips are few; their export bakes the bone axes
    auto text = take(db.export_bvh(info.id), "export");
    auto m = io::parse_bvh(text, info.name);
    if (!m.ok()) throw CommandError{info.name + ": " + m.status().ToString()};
    out.push_back({std::move(info), std::move(*m)});
  }
  if (out.empty()) throw CommandError{"source database has no BVH clips"};
  return out;
}

void cmd_bench_augment(const AugmentArgs& a) {
  if (a.jobs < 1) throw CommandError{"--jobs must be at least 1"};
  std::error_code ec;
  if (std::filesystem::exists(a.target) && std::filesystem::equivalent(a.source, a.target, ec))
    throw CommandError{"the scratch database must not be the source database"};
  Options ro;
  ro.read_only = true;
  ro.create_if_missing = false;
  auto src = open_or_fail(a.source, ro);
  auto sources = load_sources(*src);
  src.reset();
  SeededRng order(a.seed);
  seeded_shuffle(sources.begin(), sources.end(), order);
  std::unique_ptr<Database> db;
  double fill_s = 0, build_s = 0;
  BuildReport rep;
  std::size_t first_insert = a.clips;
  if (a.keep && std::filesystem::exists(a.target)) {
    db = open_or_fail(a.target, Options{});
    first_insert = std::max<std::size_t>(a.clips, take(db->stats(), "stats").clips) + a.inserts;
    std::printf("bench augment: %s kept, %zu timed inserts\n", a.target.c_str(), a.inserts);
  } else {
    std::filesystem::remove(a.target);
    std::filesystem::remove(a.target + "-lock");
    db = open_or_fail(a.target, Options{});
    std::printf("bench augment: %zu source clips -> %s, %zu clips (seed %llu), then build (%s) and %zu timed inserts\n",
                sources.size(), a.target.c_str(), a.clips, static_cast<unsigned long long>(a.seed),
                a.distance.c_str(), a.inserts);
    const auto t_fill = std::chrono::steady_clock::now();
    const std::size_t batch = 256;
    for (std::size_t first = 0; first < a.clips; first += batch) {
      auto takes = make_takes(sources, first, std::min(batch, a.clips - first), a.seed, a.jobs);
      Status s = db->write([&](WriteBatch& b) { return insert_takes(b, takes); });
      if (!s.ok()) throw CommandError{"insert: " + s.ToString()};
      std::fprintf(stderr, "\r%zu / %zu clips", std::min(first + batch, a.clips), a.clips);
    }
    std::fprintf(stderr, "\n");
    fill_s = seconds_since(t_fill);
    BuildOptions bo;
    bo.distance = a.distance;
    const auto t_build = std::chrono::steady_clock::now();
    rep = take(db->build(bo), "build");
    build_s = seconds_since(t_build);
  }
  // One k-NN query (timed): one after a write derives the search state from
  // the cached one; the first on a reopened database loads it in full; a
  // repeat only searches.
  const ClipId probe = take(db->clips(), "clips").front().id;
  QueryInput probe_query;
  probe_query.id = probe;
  auto timed_query = [&] {
    const auto t0 = std::chrono::steady_clock::now();
    take(db->knn(probe_query, 10, QueryParams{}), "query");
    return seconds_since(t0) * 1e3;
  };
  timed_query();  // the state of the built database, loaded
  // Inserts into the built database, one transaction each (embed + index),
  // each followed by a query.
  auto extra = make_takes(sources, first_insert, a.inserts, a.seed, a.jobs);
  std::vector<double> insert_ms, after_ms;
  for (const Take& t : extra) {
    const auto t0 = std::chrono::steady_clock::now();
    Status s = db->write([&](WriteBatch& b) { return insert_takes(b, {t}); });
    if (!s.ok()) throw CommandError{"insert: " + s.ToString()};
    insert_ms.push_back(seconds_since(t0) * 1e3);
    after_ms.push_back(timed_query());
  }
  std::sort(insert_ms.begin(), insert_ms.end());
  std::sort(after_ms.begin(), after_ms.end());
  db.reset();
  db = open_or_fail(a.target, Options{});
  const double full_load_ms = timed_query();
  const double search_only_ms = timed_query();
  auto st = take(db->stats(), "stats");
  if (fill_s > 0) {
    std::printf("fill (parse+features, no model)  %8.1f s   %8.1f clips/s\n", fill_s, a.clips / fill_s);
    std::printf("full build                       %8.1f s   (train %.1f s, embed %.1f s, index %.1f s of which hub radii "
                "%.1f s; %zu refs)\n",
                build_s, rep.seconds_train, rep.seconds_embed, rep.seconds_index, rep.seconds_hubs, rep.references);
  }
  if (!insert_ms.empty())
    std::printf("one insert (embed + index, own txn) p50 %.1f ms  max %.1f ms  (%zu inserts)\n",
                insert_ms[insert_ms.size() / 2], insert_ms.back(), insert_ms.size());
  if (!after_ms.empty())
    std::printf("first query after an insert p50 %.1f ms  (search state derived from the cached one; reopened: "
                "full load + query %.1f ms = %.1fx that, query alone %.1f ms)\n",
                after_ms[after_ms.size() / 2], full_load_ms, full_load_ms / after_ms[after_ms.size() / 2],
                search_only_ms);
  std::printf("database: %llu clips, %.1f MB file\n", static_cast<unsigned long long>(st.clips), st.file_bytes / 1e6);
}

}  // namespace

void add_bench_augment_command(CLI::App& bench) {
  auto a = std::make_shared<AugmentArgs>();
  auto* c = bench.add_subcommand("augment", "Scratch database of N clips augmented from a real one, built and timed");
  c->add_option("source", a->source, "database holding the real clips")->required();
  c->add_option("target", a->target, "scratch database (overwritten; keep it outside the repository)")->required();
  c->add_option("--clips", a->clips, "clips to generate before the build")->transform(whole_number(0))->capture_default_str();
  c->add_option("--inserts", a->inserts, "clips inserted one by one after the build (timed)")->transform(whole_number(0))->capture_default_str();
  c->add_option("--seed", a->seed)->transform(whole_number(0))->capture_default_str();
  c->add_option("-j,--jobs", a->jobs, "threads generating clips")->transform(whole_number(0, 256))->capture_default_str();
  c->add_option("--distance", a->distance, "database distance for the build")->capture_default_str();
  c->add_flag("--keep", a->keep, "reuse the scratch database if it exists: only the timed inserts and queries");
  c->callback([a] { cmd_bench_augment(*a); });
}

}  // namespace mocapdb::cli
