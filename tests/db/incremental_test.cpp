// Incremental equals bulk (issue 5): a database whose index is built on a
// first part of the real dataset-1 clips and that then grows one clip per
// transaction (each insert embeds and indexes the clip) verifies clean at
// every step, answers exactly like its exact scan under the metric distance
// (ERP), and keeps the same DTW recall floor as the index rebuilt in bulk
// over the same clips. Files are read in place from MOCAPDB_DATA.
// MOCAPDB_QUICK=1 (sanitizer job): fewer clips, verify every 8th step.
#include <doctest/doctest.h>

#include <algorithm>
#include <cstdlib>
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

std::vector<std::filesystem::path> dataset1_files() {
  std::vector<std::filesystem::path> files;
  for (const auto& e : std::filesystem::directory_iterator(mocapdb::testing::require_data_dir() / "bandai" / "dataset-1"))
    if (e.path().extension() == ".bvh") files.push_back(e.path());
  std::sort(files.begin(), files.end());
  std::mt19937_64 rng(17);
  std::shuffle(files.begin(), files.end(), rng);
  files.resize(std::min<std::size_t>(files.size(), quick() ? 70 : 174));
  return files;
}

BuildOptions build_options(const std::string& distance) {
  BuildOptions b;
  b.sample_frames = 1500;
  b.references = 16;
  b.per_clip_refs = 4;
  b.distance = distance;
  b.hub_neighbors = 10;  // hub reduction on (off by default): every path ranks by its score
  return b;
}

// Builds on the first `first` files, then inserts the rest one per
// transaction, checking verify() (every step, or every 8th in quick mode).
std::unique_ptr<Database> grow(const std::filesystem::path& file, const std::vector<std::filesystem::path>& files,
                               std::size_t first, const std::string& distance) {
  Options o;
  o.no_sync = true;
  auto db = Database::open(file, o);
  REQUIRE_MESSAGE(db.ok(), db.status().ToString());
  std::vector<std::filesystem::path> head(files.begin(), files.begin() + static_cast<std::ptrdiff_t>(first));
  ImportOptions io;
  io.tags.name_pattern = "dataset-{dataset}_{content}_{style}_{id}";
  REQUIRE((*db)->import(head, io).ok());
  auto built = (*db)->build(build_options(distance));
  REQUIRE_MESSAGE(built.ok(), built.status().ToString());
  for (std::size_t i = first; i < files.size(); ++i) {
    CAPTURE(files[i]);
    Status s = (*db)->write([&](WriteBatch& b) { return b.insert_file(files[i], io).status(); });
    REQUIRE_MESSAGE(s.ok(), s.ToString());
    if (!quick() || (i - first) % 8 == 0 || i + 1 == files.size()) {
      auto v = (*db)->verify();
      REQUIRE(v.ok());
      REQUIRE_MESSAGE(v->ok(), v->problems.front());
    }
  }
  auto st = (*db)->stats();
  REQUIRE(st.ok());
  CHECK(st->clips == files.size());
  CHECK(st->clips_since_index == files.size() - first);  // the index was not rebuilt
  return std::move(db).value();
}

std::vector<ClipId> some_ids(Database& db, std::size_t n) {
  auto clips = db.clips();
  REQUIRE(clips.ok());
  std::vector<ClipId> ids;
  for (const auto& c : *clips) ids.push_back(c.id);
  std::mt19937_64 rng(5);
  std::shuffle(ids.begin(), ids.end(), rng);
  ids.resize(std::min(n, ids.size()));
  return ids;
}

// Mean recall@10 of the index against the exact scan.
double dri_recall(Database& db, const std::vector<ClipId>& ids) {
  QueryParams exact, dri;
  exact.mode = "exact";
  dri.mode = "dri";
  double recall = 0;
  for (ClipId id : ids) {
    QueryInput q;
    q.id = id;
    auto a = db.knn(q, 10, exact);
    auto d = db.knn(q, 10, dri);
    REQUIRE(a.ok());
    REQUIRE_MESSAGE(d.ok(), d.status().ToString());
    std::set<ClipId> truth;
    for (const auto& h : a->hits) truth.insert(h.id);
    std::size_t same = 0;
    for (const auto& h : d->hits) same += truth.count(h.id);
    recall += static_cast<double>(same) / static_cast<double>(truth.size());
  }
  return recall / static_cast<double>(ids.size());
}

}  // namespace

TEST_CASE("incremental growth under ERP: verify clean at every step, index answers == exact scan") {
  TempDir dir;
  const auto files = dataset1_files();
  auto db = grow(dir / "erp.mocapdb", files, files.size() / 3, "erp");
  QueryParams exact, dri, naive, one_way, plain;
  exact.mode = "exact";
  dri.mode = "dri";
  naive.mode = "naive";
  one_way.mode = "one_way";
  plain.mode = "dri";
  plain.hub_weight = 0;
  std::size_t reranked = 0;
  for (ClipId id : some_ids(*db, quick() ? 8 : 25)) {
    CAPTURE(id);
    QueryInput q;
    q.id = id;
    auto a = db->knn(q, 10, exact);
    auto d = db->knn(q, 10, dri);
    REQUIRE(a.ok());
    REQUIRE_MESSAGE(d.ok(), d.status().ToString());
    REQUIRE(a->hits.size() == d->hits.size());
    for (std::size_t i = 0; i < a->hits.size(); ++i) {
      CHECK(a->hits[i].id == d->hits[i].id);
      CHECK(a->hits[i].distance == doctest::Approx(d->hits[i].distance).epsilon(1e-9));
    }
    // Hub reduction (build_options) applies the build's weight by default and every
    // path ranks by the same score, also over the clips inserted after the
    // build (their radius is the fill); weight 0 is the plain ranking.
    CHECK(d->stats.hub_weight == doctest::Approx(BuildOptions{}.hub_weight));
    CHECK(a->stats.hub_weight == d->stats.hub_weight);
    for (const QueryParams* other : {&naive, &one_way}) {
      auto o = db->knn(q, 10, *other);
      REQUIRE(o.ok());
      REQUIRE(o->hits.size() == a->hits.size());
      for (std::size_t i = 0; i < a->hits.size(); ++i) {
        CHECK(o->hits[i].id == a->hits[i].id);
        CHECK(o->hits[i].score == doctest::Approx(a->hits[i].score).epsilon(1e-9));
      }
    }
    for (std::size_t i = 0; i < d->hits.size(); ++i) {
      CHECK(d->hits[i].score < d->hits[i].distance);  // every radius > 0 here
      if (i > 0) CHECK(d->hits[i - 1].score <= d->hits[i].score);
    }
    auto p = db->knn(q, 10, plain);
    REQUIRE(p.ok());
    CHECK(p->stats.hub_weight == 0);
    for (std::size_t i = 0; i < p->hits.size(); ++i) {
      CHECK(p->hits[i].score == p->hits[i].distance);
      if (i > 0) CHECK(p->hits[i - 1].distance <= p->hits[i].distance);
      reranked += p->hits[i].id != d->hits[i].id;
    }
    const double eps = a->hits.back().distance;
    auto ra = db->range(q, eps, exact);
    auto rd = db->range(q, eps, dri);
    REQUIRE(ra.ok());
    REQUIRE(rd.ok());
    std::set<ClipId> sa, sd;
    for (const auto& h : ra->hits) sa.insert(h.id);
    for (const auto& h : rd->hits) sd.insert(h.id);
    CHECK(sa == sd);
    for (const auto& h : rd->hits) CHECK(h.score == h.distance);  // range queries: plain distances
  }
  CHECK(reranked > 0);  // the weight changes some answers
}

TEST_CASE("incremental growth under DTW keeps the recall floor of a bulk-built index") {
  TempDir dir;
  const auto files = dataset1_files();
  auto db = grow(dir / "dtw.mocapdb", files, files.size() / 3, "dtw");
  const auto ids = some_ids(*db, quick() ? 10 : 40);
  const double grown = dri_recall(*db, ids);
  // The same clips and model, references re-selected over all of them.
  BuildOptions again = build_options("dtw");
  again.reindex = true;
  REQUIRE(db->build(again).ok());
  const double bulk = dri_recall(*db, ids);
  MESSAGE("DTW recall@10 vs exact: grown " << grown << ", bulk " << bulk << " (" << files.size() << " clips, "
                                           << files.size() / 3 << " at build)");
  CHECK(grown >= 0.95);  // the floor of the bulk real-data test (real_data_test.cpp)
  CHECK(bulk >= 0.95);
}
