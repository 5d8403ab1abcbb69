// The database on the real dev data (../shared/data, read in place, never
// copied): every Bandai and CMU clip imports with its tags, verify is clean,
// the model embeds every clip, the index answers exactly like the exact scan
// under the metric distance (ERP), and with calibrated slack under DTW keeps
// its recall floor.
//
// MOCAPDB_QUICK=1 (the sanitizer job): the shared database holds only Bandai
// dataset 1 + CMU, and the tests of unseen styles query every third take
// (thin_when_quick).
#include <doctest/doctest.h>

#include <algorithm>
#include <cstdlib>
#include <fstream>
#include <map>
#include <memory>
#include <random>
#include <set>

#include "mocapdb/database.h"
#include "test_support.h"

using namespace mocapdb;
using mocapdb::testing::TempDir;

namespace {

bool quick() {
  const char* q = std::getenv("MOCAPDB_QUICK");
  return q && *q && *q != '0';
}

std::vector<std::filesystem::path> motion_files(const std::filesystem::path& dir) {
  std::vector<std::filesystem::path> files;
  for (const auto& e : std::filesystem::recursive_directory_iterator(dir)) {
    auto ext = e.path().extension().string();
    if (ext == ".bvh" || ext == ".amc") files.push_back(e.path());
  }
  std::sort(files.begin(), files.end());
  return files;
}

struct RealDb {
  TempDir dir;
  std::unique_ptr<Database> db;
  std::size_t bandai = 0, cmu = 0;
};

RealDb& real_db() {
  static std::unique_ptr<RealDb> r = [] {
    auto holder = std::make_unique<RealDb>();
    RealDb& x = *holder;
    auto data = mocapdb::testing::require_data_dir();
    Options o;
    o.no_sync = true;
    auto db = Database::open(x.dir / "real.mocapdb", o);
    REQUIRE_MESSAGE(db.ok(), db.status().ToString());
    x.db = std::move(db).value();
    std::vector<std::filesystem::path> bandai = motion_files(data / "bandai" / "dataset-1");
    if (!quick()) {
      auto d2 = motion_files(data / "bandai" / "dataset-2");
      bandai.insert(bandai.end(), d2.begin(), d2.end());
    }
    ImportOptions io;
    io.tags.name_pattern = "dataset-{dataset}_{content}_{style}_{id}";
    auto rb = x.db->import(bandai, io);
    REQUIRE_MESSAGE(rb.ok(), rb.status().ToString());
    REQUIRE_MESSAGE(rb->failures.empty(), (rb->failures.empty() ? "" : rb->failures.front().error));
    x.bandai = rb->inserted.size();
    ImportOptions cmu;
    cmu.tags.fixed["source"] = "cmu";
    auto rc = x.db->import(motion_files(data / "cmu"), cmu);
    REQUIRE_MESSAGE(rc.ok(), rc.status().ToString());
    REQUIRE_MESSAGE(rc->failures.empty(), (rc->failures.empty() ? "" : rc->failures.front().error));
    x.cmu = rc->inserted.size();
    BuildOptions b;
    b.distance = "dtw";
    b.sample_frames = quick() ? 1200 : 3000;
    auto built = x.db->build(b);
    REQUIRE_MESSAGE(built.ok(), built.status().ToString());
    return holder;
  }();
  return *r;
}

std::vector<ClipId> sample_ids(Database& db, std::size_t n, std::uint64_t seed) {
  auto clips = db.clips();
  REQUIRE(clips.ok());
  std::vector<ClipId> ids;
  for (const auto& c : *clips)
    if (c.tags.count("content")) ids.push_back(c.id);
  std::mt19937_64 rng(seed);
  std::shuffle(ids.begin(), ids.end(), rng);
  ids.resize(std::min(n, ids.size()));
  return ids;
}

// A new database in dir holding `files`, tagged from their Bandai names.
std::unique_ptr<Database> bandai_db(const std::filesystem::path& file, const std::vector<std::filesystem::path>& files) {
  Options o;
  o.no_sync = true;
  auto db = Database::open(file, o);
  REQUIRE_MESSAGE(db.ok(), db.status().ToString());
  ImportOptions io;
  io.tags.name_pattern = "dataset-{dataset}_{content}_{style}_{id}";
  auto imported = (*db)->import(files, io);
  REQUIRE_MESSAGE(imported.ok(), imported.status().ToString());
  REQUIRE(imported->inserted.size() == files.size());
  return std::move(db).value();
}

// Every third of `files` under the sanitizers' build (quick()), else all.
void thin_when_quick(std::vector<std::filesystem::path>& files) {
  if (!quick()) return;
  std::vector<std::filesystem::path> some;
  for (std::size_t i = 0; i < files.size(); i += 3) some.push_back(files[i]);
  files.swap(some);
}

// Bandai takes of `dataset` ("1" or "2") of these contents whose name goes
// on with `style` after the content (e.g. "active_"; "" = every style), sorted.
std::vector<std::filesystem::path> bandai_takes(const std::string& dataset, const std::vector<std::string>& contents,
                                                const std::string& style) {
  std::vector<std::filesystem::path> out;
  const std::string prefix = "dataset-" + dataset + "_";
  for (const auto& f : motion_files(mocapdb::testing::require_data_dir() / "bandai" / ("dataset-" + dataset))) {
    const std::string name = f.stem().string();
    for (const std::string& c : contents)
      if (name.rfind(prefix + c + "_" + style, 0) == 0) out.push_back(f);
  }
  return out;
}

// Bandai dataset-2 takes of six contents (walk, run, waves and raise-ups of
// either hand) performed in `style`, sorted.
std::vector<std::filesystem::path> six_content_takes(const std::string& style) {
  return bandai_takes("2", {"walk", "run", "wave-left-hand", "wave-right-hand", "raise-up-left-hand", "raise-up-right-hand"},
                      style + "_");
}

// A CMU BVH file with its motion repeated `times` times (CMU files may be
// rewritten; the result goes to a temporary folder).
std::filesystem::path repeated_bvh(const std::filesystem::path& source, int times, const std::filesystem::path& out) {
  std::ifstream in(source);
  REQUIRE(in.good());
  std::vector<std::string> header, frames;
  std::string line, frame_time;
  bool motion = false;
  while (std::getline(in, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (!motion) {
      header.push_back(line);
      motion = line.rfind("MOTION", 0) == 0;
    } else if (line.rfind("Frames:", 0) == 0) {
    } else if (line.rfind("Frame Time:", 0) == 0) {
      frame_time = line;
    } else if (!line.empty()) {
      frames.push_back(line);
    }
  }
  REQUIRE(!frames.empty());
  std::ofstream o(out);
  for (const auto& h : header) o << h << "\n";
  o << "Frames: " << frames.size() * static_cast<std::size_t>(times) << "\n" << frame_time << "\n";
  for (int t = 0; t < times; ++t)
    for (const auto& f : frames) o << f << "\n";
  REQUIRE(o.good());
  return out;
}

}  // namespace

TEST_CASE("real data: every clip imports with its tags and verify is clean") {
  auto& r = real_db();
  CHECK(r.bandai == (quick() ? 174u : 174u + 1049u));
  CHECK(r.cmu == 9u);
  auto walk = r.db->clips({{"dataset", "1"}, {"content", "walk"}});
  REQUIRE(walk.ok());
  CHECK(walk->size() > 5);
  auto stats = r.db->stats();
  REQUIRE(stats.ok());
  CHECK(stats->model_version == 1);
  CHECK(stats->index_version == 1);
  CHECK(stats->tag_counts["dataset"].size() == (quick() ? 1u : 2u));
  auto v = r.db->verify();
  REQUIRE(v.ok());
  CHECK_MESSAGE(v->ok(), (v->problems.empty() ? "" : v->problems.front()));
}

TEST_CASE("real data: export reproduces the imported file's channels") {
  auto& r = real_db();
  auto clips = r.db->clips({{"content", "kick"}});
  REQUIRE(clips.ok());
  REQUIRE_FALSE(clips->empty());
  auto text = r.db->export_bvh(clips->front().id);
  REQUIRE_MESSAGE(text.ok(), text.status().ToString());
  TempDir dir;
  auto out = dir / "roundtrip.bvh";
  {
    std::ofstream f(out);
    f << *text;
  }
  Options o;
  o.no_sync = true;
  auto db2 = Database::open(dir / "rt.mocapdb", o);
  REQUIRE(db2.ok());
  std::vector<std::filesystem::path> files{out};
  auto imp = (*db2)->import(files, ImportOptions{});
  REQUIRE(imp.ok());
  REQUIRE(imp->inserted.size() == 1);
  auto again = (*db2)->export_bvh(imp->inserted[0]);
  REQUIRE(again.ok());
  CHECK(*again == *text);  // write(parse(write(m))) == write(m): values round-trip exactly
}

TEST_CASE("real data: with ERP (a metric) the index answers exactly like the exact scan") {
  auto& r = real_db();
  BuildOptions b;
  b.distance = "erp";
  b.index_only = true;
  auto built = r.db->build(b);
  REQUIRE_MESSAGE(built.ok(), built.status().ToString());
  QueryParams exact, dri;
  exact.mode = "exact";
  dri.mode = "dri";
  std::size_t compared = 0;
  for (ClipId id : sample_ids(*r.db, quick() ? 10 : 30, 11)) {
    QueryInput q;
    q.id = id;
    auto a = r.db->knn(q, 10, exact);
    auto d = r.db->knn(q, 10, dri);
    REQUIRE_MESSAGE(a.ok(), a.status().ToString());
    REQUIRE_MESSAGE(d.ok(), d.status().ToString());
    // Exact bounds: the check never fails, and auto keeps every query on the index.
    CHECK(d->stats.references_missed == 0);
    CHECK(d->stats.answer_slack_needed == 0);
    auto automatic = r.db->knn(q, 10, {});
    REQUIRE(automatic.ok());
    CHECK(automatic->stats.path == "dri");
    CHECK(automatic->stats.fallback.empty());
    REQUIRE(a->hits.size() == d->hits.size());
    for (std::size_t i = 0; i < a->hits.size(); ++i) {
      CHECK(a->hits[i].id == d->hits[i].id);
      CHECK(a->hits[i].distance == doctest::Approx(d->hits[i].distance).epsilon(1e-9));
    }
    // Range at the 10th distance: the same set.
    double eps = a->hits.back().distance;
    auto ra = r.db->range(q, eps, exact);
    auto rd = r.db->range(q, eps, dri);
    REQUIRE(ra.ok());
    REQUIRE(rd.ok());
    std::set<ClipId> sa, sd;
    for (const auto& h : ra->hits) sa.insert(h.id);
    for (const auto& h : rd->hits) sd.insert(h.id);
    CHECK(sa == sd);
    ++compared;
  }
  CHECK(compared > 0);
  {  // a take far longer than every stored clip stays on the index too
    TempDir dir;
    QueryInput q;
    q.file = repeated_bvh(mocapdb::testing::require_data_dir() / "cmu" / "bvh" / "131_02.bvh", 32, dir / "x32.bvh");
    auto a = r.db->knn(q, 10, exact);
    auto automatic = r.db->knn(q, 10, {});
    REQUIRE(a.ok());
    REQUIRE(automatic.ok());
    CHECK(automatic->stats.path == "dri");
    CHECK(automatic->stats.fallback.empty());
    REQUIRE(a->hits.size() == automatic->hits.size());
    for (std::size_t i = 0; i < a->hits.size(); ++i) CHECK(a->hits[i].id == automatic->hits[i].id);
  }
  // Back to DTW (the other tests expect it).
  b.distance = "dtw";
  REQUIRE(r.db->build(b).ok());
}

TEST_CASE("real data: DTW index with calibrated slack keeps recall >= 0.95 of the exact k-NN") {
  auto& r = real_db();
  QueryParams exact, dri;
  exact.mode = "exact";
  dri.mode = "dri";
  double recall = 0;
  std::size_t n = 0;
  for (ClipId id : sample_ids(*r.db, quick() ? 10 : 60, 5)) {
    QueryInput q;
    q.id = id;
    auto a = r.db->knn(q, 10, exact);
    auto d = r.db->knn(q, 10, dri);
    REQUIRE(a.ok());
    REQUIRE(d.ok());
    std::set<ClipId> truth;
    for (const auto& h : a->hits) truth.insert(h.id);
    std::size_t same = 0;
    for (const auto& h : d->hits) same += truth.count(h.id);
    recall += static_cast<double>(same) / static_cast<double>(truth.size());
    ++n;
  }
  recall /= static_cast<double>(n);
  MESSAGE("DTW DRI recall@10 vs exact: " << recall);
  CHECK(recall >= 0.95);
}

TEST_CASE("real data: index answers are the same on one core and on several") {
  auto& r = real_db();
  QueryParams one, three;
  one.mode = three.mode = "dri";
  one.threads = 1;
  three.threads = 3;  // more workers than this machine may have: rounds still fixed
  std::size_t compared = 0;
  // The default hands over only rounds long enough to pay, which depends on
  // the machine's speed; the seam at 0 hands over every round after the
  // first two, so that the threaded rounds are always compared too.
  struct SeamGuard {
    ~SeamGuard() { ::unsetenv("MOCAPDB_QUERY_BATCH_MIN_SECONDS"); }
  } seam_guard;
  for (const bool every_round : {false, true}) {
    CAPTURE(every_round);
    if (every_round) ::setenv("MOCAPDB_QUERY_BATCH_MIN_SECONDS", "0", 1);
    for (ClipId id : sample_ids(*r.db, quick() ? 10 : 40, 11)) {
      CAPTURE(id);
      QueryInput q;
      q.id = id;
      auto a = r.db->knn(q, 10, one);
      auto b = r.db->knn(q, 10, three);
      REQUIRE(a.ok());
      REQUIRE(b.ok());
      REQUIRE(a->hits.size() == b->hits.size());
      for (std::size_t i = 0; i < a->hits.size(); ++i) {
        CHECK(a->hits[i].id == b->hits[i].id);
        CHECK(a->hits[i].distance == b->hits[i].distance);
      }
      CHECK(a->stats.distances_computed + a->stats.dropped_by_lower_bound ==
            b->stats.distances_computed + b->stats.dropped_by_lower_bound);
      const double eps = a->hits.back().distance;
      auto ra = r.db->range(q, eps, one);
      auto rb = r.db->range(q, eps, three);
      REQUIRE(ra.ok());
      REQUIRE(rb.ok());
      REQUIRE(ra->hits.size() == rb->hits.size());
      for (std::size_t i = 0; i < ra->hits.size(); ++i) {
        CHECK(ra->hits[i].id == rb->hits[i].id);
        CHECK(ra->hits[i].distance == rb->hits[i].distance);
      }
      compared += a->stats.distances_computed;
    }
  }
  CHECK(compared > 0);
  QueryParams bad;
  bad.threads = -1;
  QueryInput q;
  q.id = sample_ids(*r.db, 1, 1).front();
  CHECK(r.db->knn(q, 5, bad).status().IsInvalidArgument());
  bad.threads = 100000;  // would be a thread (and scratch) per unit
  CHECK(r.db->knn(q, 5, bad).status().IsInvalidArgument());
}

void check_same_answers(const QueryResult& a, const QueryResult& b) {
  REQUIRE(a.hits.size() == b.hits.size());
  for (std::size_t i = 0; i < a.hits.size(); ++i) {
    CHECK(a.hits[i].id == b.hits[i].id);
    CHECK(a.hits[i].distance == b.hits[i].distance);
  }
}

// Measured on the dev data (docs/INDEX.md, session 16): a take 32 times as
// long as CMU 131_02 (5.5 min), many times longer than every stored clip,
// has DTW distances that grow with each reference's length, so the slack's
// bounds drop its true neighbours; the index alone answered 0 of 10 under
// plain DTW. Under the Round-13 distance (DTW + ERP term) it keeps 9-10;
// the length rule stays (it was measured under plain DTW, and a kept answer
// here is one query), so auto still scans such a query.
TEST_CASE("real data: a query far longer than the stored clips is answered by the scan, and the index's check sees why") {
  auto& r = real_db();
  auto data = mocapdb::testing::require_data_dir();
  TempDir dir;
  QueryInput q;
  q.file = repeated_bvh(data / "cmu" / "bvh" / "131_02.bvh", 32, dir / "131_02_x32.bvh");
  QueryParams exact, dri, automatic;
  exact.mode = "exact";
  dri.mode = "dri";
  auto truth = r.db->knn(q, 10, exact);
  auto index = r.db->knn(q, 10, dri);
  auto answer = r.db->knn(q, 10, automatic);
  REQUIRE_MESSAGE(truth.ok(), truth.status().ToString());
  REQUIRE(index.ok());
  REQUIRE(answer.ok());
  REQUIRE(truth->hits.size() == 10);
  std::set<ClipId> truth_ids;
  for (const auto& h : truth->hits) truth_ids.insert(h.id);
  std::size_t kept = 0;
  for (const auto& h : index->hits) kept += truth_ids.count(h.id);
  MESSAGE("index alone: " << index->hits.size() << " hits, " << kept << " of the exact 10; references missed "
          << index->stats.references_missed << ", answers' slack needed " << index->stats.answer_slack_needed);
  // Measured under the Round-13 distance: 10 of 10 in the release build, 9
  // under the sanitizers' build (distances differ in their last bits, and
  // the calibrated slack with them); plain DTW: 0 of 10.
  CHECK(kept >= 8);
  CHECK(index->stats.fallback.empty());  // an explicit mode answers as asked, its check reported
  CHECK(answer->stats.fallback == "query_length");
  CHECK(answer->stats.path == "exact_scan");
  CHECK(answer->stats.reference_distances == 0);  // the index was not tried
  check_same_answers(*answer, *truth);
  QueryParams unsafe;  // DTW at slack 0: the length rule still applies
  unsafe.slack = 0;
  auto at_zero = r.db->knn(q, 10, unsafe);
  REQUIRE(at_zero.ok());
  CHECK(at_zero->stats.fallback == "query_length");
  // A range query too, at the exact 10th distance.
  const double eps = truth->hits.back().distance;
  auto range = r.db->range(q, eps, automatic);
  auto range_truth = r.db->range(q, eps, exact);
  REQUIRE(range.ok());
  REQUIRE(range_truth.ok());
  CHECK(range->stats.fallback == "query_length");
  check_same_answers(*range, *range_truth);
}

TEST_CASE("real data: auto answers by the scan where the index's check of its answers fails, and rarely otherwise") {
  auto& r = real_db();
  QueryParams exact, automatic, unsafe;
  exact.mode = "exact";
  unsafe.slack = 0;  // the paper's bounds: DTW breaks them on many queries
  std::size_t fallbacks = 0, unsafe_fallbacks = 0, queries = 0;
  for (ClipId id : sample_ids(*r.db, quick() ? 20 : 100, 23)) {
    CAPTURE(id);
    QueryInput s;
    s.id = id;
    auto a = r.db->knn(s, 10, automatic);
    auto u = r.db->knn(s, 10, unsafe);
    auto e = r.db->knn(s, 10, exact);
    REQUIRE(a.ok());
    REQUIRE(u.ok());
    REQUIRE(e.ok());
    ++queries;
    fallbacks += a->stats.fallback == "answer_check";
    CHECK(a->stats.path == (a->stats.fallback.empty() ? "dri" : "exact_scan"));
    if (u->stats.fallback == "answer_check") {
      ++unsafe_fallbacks;
      CHECK(u->stats.reference_distances > 0);  // the index ran first
      check_same_answers(*u, *e);
    }
  }
  // A k of every clip prunes nothing: never checked, never sent to the scan.
  auto clips = r.db->clips();
  REQUIRE(clips.ok());
  for (ClipId id : sample_ids(*r.db, 10, 29)) {
    QueryInput s;
    s.id = id;
    auto all = r.db->knn(s, clips->size() + 5, automatic);
    REQUIRE(all.ok());
    CHECK(all->stats.fallback != "answer_check");
    CHECK(all->stats.answer_slack_needed == 0);
  }
  MESSAGE(fallbacks << " of " << queries << " stored-clip queries failed the check at the calibrated slack, "
          << unsafe_fallbacks << " at slack 0");
  CHECK(fallbacks * 10 <= queries);  // the calibrated slack's queries mostly pass
  CHECK(unsafe_fallbacks > fallbacks);
}

TEST_CASE("real data: tag filters keep exactly the tagged clips on every path; auto scans filters that keep few") {
  auto& r = real_db();
  auto clips = r.db->clips();
  REQUIRE(clips.ok());
  std::map<ClipId, const ClipInfo*> by_id;
  for (const ClipInfo& c : *clips) by_id[c.id] = &c;
  struct Filter {
    std::map<std::string, std::string> keep;
    std::vector<std::pair<std::string, std::string>> drop;
  };
  const std::vector<Filter> filters = {
      {{{"content", "walk"}}, {}},                          // few (7 % of the full data, 16 % of the quick)
      {{{"dataset", "2"}, {"style", "normal"}}, {}},       // two tags at once
      {{{"style", "active"}}, {}},                          // about half (48 %)
      {{{"dataset", "2"}}, {}},                             // 85 %
      {{}, {{"content", "walk"}}},                          // most (93 %; 84 % of the quick data)
      {{}, {{"content", "bow"}}},                           // nearly all (99 %; 92 %)
      {{}, {{"dataset", "1"}, {"source", "cmu"}}},          // two exclusions
      {{{"dataset", "1"}}, {{"content", "bow"}}},           // keep and drop
      {{{"content", "no-such-content"}}, {}},               // nothing
  };
  const auto eligible = [&](const Filter& f, ClipId id) {
    const ClipInfo& c = *by_id.at(id);
    for (const auto& [k, v] : f.keep)
      if (!c.tags.count(k) || c.tags.at(k) != v) return false;
    for (const auto& [k, v] : f.drop)
      if (c.tags.count(k) && c.tags.at(k) == v) return false;
    return true;
  };
  QueryParams naive;
  naive.mode = "naive";
  std::size_t scanned_by_rule = 0, kept_on_index = 0, range_on_index = 0, index_found = 0, index_wanted = 0;
  for (const Filter& f : filters) {
    std::size_t kept = 0;
    for (const ClipInfo& c : *clips) kept += eligible(f, c.id);
    const double share = static_cast<double>(kept) / static_cast<double>(clips->size());
    CAPTURE(share);
    for (ClipId id : sample_ids(*r.db, quick() ? 6 : 12, 41)) {
      CAPTURE(id);
      QueryInput q;
      q.id = id;
      // Brute force: the full naive ranking, then the filter.
      auto all = r.db->knn(q, clips->size(), naive);
      REQUIRE(all.ok());
      std::vector<ClipId> want;
      for (const Hit& h : all->hits)
        if (eligible(f, h.id) && want.size() < 10) want.push_back(h.id);
      for (const char* mode : {"naive", "exact", "dri", "auto"}) {
        CAPTURE(mode);
        QueryParams p;
        p.mode = mode;
        p.tag_filter = f.keep;
        p.tag_exclude = f.drop;
        auto knn = r.db->knn(q, 10, p);
        REQUIRE_MESSAGE(knn.ok(), knn.status().ToString());
        std::vector<ClipId> got;
        for (const Hit& h : knn->hits) {
          CHECK(eligible(f, h.id));
          got.push_back(h.id);
        }
        // The scans, and auto when the scan answered, equal brute force; the
        // index may miss one (the slack), counted below.
        if (knn->stats.path != "dri") {
          CHECK(got == want);
        } else {
          std::size_t same = 0;
          for (ClipId got_id : got) same += std::count(want.begin(), want.end(), got_id);
          index_found += same;
          index_wanted += want.size();
        }
        if (std::string(mode) == "auto") {
          // DTW k-NN: the index only for a filter keeping >= half of the
          // clips (a query the length rule sends to the scan is not tried).
          if (knn->stats.fallback != "query_length") CHECK((knn->stats.fallback == "tag_filter") == (share < 0.5));
          if (knn->stats.fallback == "tag_filter") CHECK(knn->stats.path == "exact_scan");
          scanned_by_rule += knn->stats.fallback == "tag_filter";
          kept_on_index += share >= 0.5;  // the rule's other side is exercised
          // Range: the rule is the scan's cost only (>= 25 % on the index).
          auto range = r.db->range(q, 30, p);
          REQUIRE(range.ok());
          if (range->stats.fallback != "query_length") CHECK((range->stats.fallback == "tag_filter") == (share < 0.25));
          range_on_index += share >= 0.25 && share < 0.5;
          for (const Hit& h : range->hits) CHECK(eligible(f, h.id));
        }
      }
    }
  }
  CHECK(scanned_by_rule > 0);
  CHECK(kept_on_index > 0);
  if (!quick()) CHECK(range_on_index > 0);
  REQUIRE(index_wanted > 0);
  CHECK(static_cast<double>(index_found) >= 0.95 * static_cast<double>(index_wanted));
}

// What the defaults were chosen for (docs/DEFAULTS.md, Round 7): clips of a
// style the database has never seen. A database of six dataset-2 contents
// performed `normal` (the model trained on them only) is queried with the
// `active` takes of the same contents, by file through the out-of-sample
// extension. Measured with the defaults: P@1 0.997, P@10 0.995 over the 365
// takes; the previous defaults (velocities 2, band 0.2) 0.85 / 0.85.
TEST_CASE("real data: takes of a style the database lacks find their content, by file, on the index as on the scan") {
  std::vector<std::filesystem::path> stored = six_content_takes("normal"), queries = six_content_takes("active");
  REQUIRE(stored.size() == 292);
  REQUIRE(queries.size() == 365);
  thin_when_quick(queries);
  TempDir dir;
  auto db = bandai_db(dir / "normal.mocapdb", stored);
  REQUIRE(db->build(BuildOptions{}).ok());

  QueryParams exact;
  exact.mode = "exact";
  double p1 = 0, p10 = 0, recall = 0;
  std::size_t on_index = 0;
  double recall_on_index = 0;
  for (const auto& f : queries) {
    CAPTURE(f);
    const std::string content = f.stem().string().substr(10, f.stem().string().find("_active_") - 10);
    QueryInput q;
    q.file = f;
    auto r = db->knn(q, 10, {});
    auto e = db->knn(q, 10, exact);
    REQUIRE_MESSAGE(r.ok(), r.status().ToString());
    REQUIRE(e.ok());
    REQUIRE(r->hits.size() == 10);
    // Active takes are faster, so shorter: many lie below the 1st percentile
    // of the stored (normal) takes' lengths, but only one below half of it.
    CHECK(r->stats.path == (r->stats.fallback.empty() ? "dri" : "exact_scan"));
    on_index += r->stats.fallback.empty();
    std::set<ClipId> truth;
    for (const Hit& h : e->hits) truth.insert(h.id);
    std::size_t relevant = 0, same = 0;
    for (const Hit& h : r->hits) {
      relevant += h.tags.at("content") == content;
      same += truth.count(h.id);
    }
    p1 += r->hits[0].tags.at("content") == content;
    p10 += static_cast<double>(relevant) / 10;
    recall += static_cast<double>(same) / 10;
    if (r->stats.fallback.empty()) recall_on_index += static_cast<double>(same) / 10;
  }
  const double n = static_cast<double>(queries.size());
  MESSAGE("unseen style (active -> normal), " << queries.size() << " takes: P@1 " << p1 / n << ", P@10 " << p10 / n
                                               << ", recall vs exact " << recall / n << ", " << on_index
                                               << " answered by the index at recall "
                                               << recall_on_index / static_cast<double>(on_index));
  CHECK(p1 / n >= 0.95);
  CHECK(p10 / n >= 0.95);
  CHECK(recall / n >= 0.99);
  // Measured: 364 of 365 (at the 1st percentile itself, without the half: 173).
  CHECK(on_index * 10 >= queries.size() * 9);
  CHECK(recall_on_index / static_cast<double>(on_index) >= 0.99);
  // eval --queries over the same files, labelled by their names, scores them
  // as counted above.
  EvalOptions eo;
  eo.tag = "content";
  eo.query_files = queries;
  eo.query_import.tags.name_pattern = "dataset-{dataset}_{content}_{style}_{id}";
  auto ev = db->evaluate(eo);
  REQUIRE_MESSAGE(ev.ok(), ev.status().ToString());
  CHECK(ev->path == "dri");
  CHECK(ev->fallbacks == queries.size() - on_index);
  CHECK(ev->overall.queries == queries.size());
  CHECK(ev->skipped_queries == 0);
  CHECK(ev->failures.empty());
  CHECK(ev->overall.precision_at_1 == doctest::Approx(p1 / n));
  CHECK(ev->overall.precision_at_k == doctest::Approx(p10 / n));
  CHECK(ev->recall_vs_exact == doctest::Approx(recall / n));
}

// The other way round (docs/DEFAULTS.md, Round 12): a database of the six
// contents' `active` takes queried with their `normal` ones. Normal takes
// are slower and longer; without speed normalisation the waves' velocity
// profiles match the quick raise-ups better than the brisker waves.
TEST_CASE("real data: normal takes against a database of active ones find their content with speed normalisation") {
  std::vector<std::filesystem::path> stored = six_content_takes("active"), queries = six_content_takes("normal");
  REQUIRE(stored.size() == 365);
  REQUIRE(queries.size() == 292);
  thin_when_quick(queries);
  TempDir dir;
  auto db = bandai_db(dir / "active.mocapdb", stored);
  QueryParams exact;
  exact.mode = "exact";
  // 0: plain DTW, 1: plain DTW with speed normalisation, 2: the defaults
  // (speed normalisation and DTW's ERP term). Each build keeps the default
  // yaw smoothing (Round 14; measured then: 0.894 / 0.986 / 1.000).
  double p1[3] = {0, 0, 0}, recall = 0;
  for (int normalize = 0; normalize < 3; ++normalize) {
    BuildOptions b;
    b.speed_normalize = normalize >= 1;
    if (normalize < 2) b.erp_weight = 0;
    b.retrain = true;
    REQUIRE(db->build(b).ok());
    for (const auto& f : queries) {
      const std::string content = f.stem().string().substr(10, f.stem().string().find("_normal_") - 10);
      QueryInput q;
      q.file = f;
      auto e = db->knn(q, 10, exact);
      REQUIRE_MESSAGE(e.ok(), e.status().ToString());
      REQUIRE(e->hits.size() == 10);
      p1[normalize] += e->hits[0].tags.at("content") == content;
      if (normalize == 2) {  // the defaults: how much of the exact answer auto keeps
        auto a = db->knn(q, 10, {});
        REQUIRE(a.ok());
        std::set<ClipId> truth;
        for (const Hit& h : e->hits) truth.insert(h.id);
        for (const Hit& h : a->hits) recall += static_cast<double>(truth.count(h.id)) / 10;
      }
    }
    p1[normalize] /= static_cast<double>(queries.size());
  }
  recall /= static_cast<double>(queries.size());
  MESSAGE("normal takes against active ones (" << queries.size() << "), exact P@1: " << p1[0]
                                               << " without speed normalisation, " << p1[1] << " with it, " << p1[2]
                                               << " with the ERP term too; auto's recall " << recall);
  CHECK(p1[1] >= 0.9);
  CHECK(p1[1] >= p1[0] + 0.05);
  CHECK(p1[2] >= p1[1] - 0.01);
  // Measured 1.000 under the Round-13 distance. Plain DTW kept 0.978 (37 of
  // 292 answered by the scan after the answers' check): one style, six
  // contents, so only 3 references survive the omega exclusion, and queries
  // of another style met bounds calibrated on none like them.
  CHECK(recall >= 0.99);
}

// Yaw smoothing (docs/DEFAULTS.md, Round 14): a database of dataset-2's
// `active` walks and walk-turns plus dataset-1's walks (every style),
// queried with dataset-2's `normal` walks and walk-turns. A slow turning
// walk's raw yaw rate is mostly the pelvis's swing, which a straight walk
// has too; the blend with its mean over +-1 s keeps the turn.
// Measured (exact scan): P@1 0.677 without, 0.914 with it (93 queries).
TEST_CASE("real data: yaw smoothing tells slow walk-turns from straight walks") {
  const std::vector<std::string> walks = {"walk", "walk-turn-left", "walk-turn-right"};
  std::vector<std::filesystem::path> stored = bandai_takes("2", walks, "active_"), queries = bandai_takes("2", walks, "normal_");
  const auto d1 = bandai_takes("1", {"walk"}, "");
  REQUIRE(stored.size() == 114);
  REQUIRE(queries.size() == 93);
  REQUIRE(d1.size() == 30);
  stored.insert(stored.end(), d1.begin(), d1.end());
  thin_when_quick(queries);
  TempDir dir;
  auto db = bandai_db(dir / "walks.mocapdb", stored);
  QueryParams exact;
  exact.mode = "exact";
  double p1[2] = {0, 0};
  for (int smoothed = 0; smoothed < 2; ++smoothed) {
    BuildOptions b;
    b.yaw_smoothing = smoothed ? 1.0 : 0.0;
    b.retrain = true;
    REQUIRE(db->build(b).ok());
    for (const auto& f : queries) {
      const std::string name = f.stem().string();
      const std::string content = name.substr(10, name.find("_normal_") - 10);
      QueryInput q;
      q.file = f;
      auto e = db->knn(q, 1, exact);
      REQUIRE_MESSAGE(e.ok(), e.status().ToString());
      REQUIRE(e->hits.size() == 1);
      p1[smoothed] += e->hits[0].tags.at("content") == content;
    }
    p1[smoothed] /= static_cast<double>(queries.size());
  }
  MESSAGE("normal walks and walk-turns (" << queries.size() << "), exact P@1: " << p1[0] << " without yaw smoothing, "
                                          << p1[1] << " with it");
  CHECK(p1[1] >= 0.85);
  CHECK(p1[1] >= p1[0] + 0.1);
}

// The discriminant part (build --discriminant-tag content) where it should
// help: Bandai dataset-1 performs each content in 15 styles; stored are 10
// of them (tagged by file name), queried by file the other 5 (angry, happy,
// old, proud, tired, as bench/holdout_styles.sh). The tagged clips span many
// styles, so the discriminant directions are the ones that hold across styles.
// Measured: P@1 0.800 -> 0.836, P@10 0.553 -> 0.653 under the Round-7
// defaults; under Round 12's (speed normalisation, d16) the plain model
// already finds more (P@1 0.891, P@10 0.575) and the part trades P@1 for
// P@10: 0.855 / 0.645 (two queries of 55 fewer at rank 1).
TEST_CASE("real data: a discriminant part trained on many styles finds more of a new style's content") {
  auto data = mocapdb::testing::require_data_dir();
  const std::set<std::string> held_out = {"angry", "happy", "old", "proud", "tired"};
  std::vector<std::filesystem::path> stored, queries;
  for (const auto& f : motion_files(data / "bandai" / "dataset-1")) {
    const std::string name = f.stem().string();  // dataset-1_{content}_{style}_{id}
    const auto a = name.find('_'), b = name.find('_', a + 1), c = name.find('_', b + 1);
    (held_out.count(name.substr(b + 1, c - b - 1)) ? queries : stored).push_back(f);
  }
  REQUIRE(stored.size() == 119);
  REQUIRE(queries.size() == 55);
  TempDir dir;
  auto db = bandai_db(dir / "styles.mocapdb", stored);
  auto score = [&](const BuildOptions& b, const std::string& label) {
    auto built = db->build(b);
    REQUIRE_MESSAGE(built.ok(), built.status().ToString());
    double p1 = 0, p10 = 0;
    for (const auto& f : queries) {
      const std::string name = f.stem().string();
      const auto a = name.find('_');
      const std::string content = name.substr(a + 1, name.find('_', a + 1) - a - 1);
      QueryInput q;
      q.file = f;
      auto r = db->knn(q, 10, {});
      REQUIRE_MESSAGE(r.ok(), r.status().ToString());
      REQUIRE(r->hits.size() == 10);
      std::size_t relevant = 0;
      for (const Hit& h : r->hits) relevant += h.tags.at("content") == content;
      p1 += r->hits[0].tags.at("content") == content;
      p10 += static_cast<double>(relevant) / 10;
    }
    const double n = static_cast<double>(queries.size());
    MESSAGE(label << ": P@1 " << p1 / n << ", P@10 " << p10 / n << " (discriminant dims " << built->discriminant_dims
                  << ")");
    return std::pair{p1 / n, p10 / n};
  };
  BuildOptions plain;
  plain.retrain = true;
  BuildOptions supervised = plain;
  supervised.discriminant_tag = "content";
  const auto [p1_plain, p10_plain] = score(plain, "dataset-1 unseen styles, unsupervised");
  const auto [p1_sup, p10_sup] = score(supervised, "dataset-1 unseen styles, discriminant on content");
  CHECK(p10_sup >= p10_plain + 0.05);
  CHECK(p1_sup >= p1_plain - 0.05);
}
