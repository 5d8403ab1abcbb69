// Subsequence queries through the database (QueryParams::subsequence,
// `query --subsequence`): a stretch cut from a stored take is found in that
// take at the seconds it was cut from; the scan equals its naive form; what
// does not apply is refused.
#include <doctest/doctest.h>

#include <cmath>
#include <limits>
#include <map>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "db_test_util.h"
#include "engine/db/records.h"
#include "test_support.h"

namespace mocapdb {
namespace {

using dbtest::cmu_files;
using dbtest::open_db;
using dbtest::read_file;
using dbtest::run_cli;
using dbtest::small_build;
using dbtest::write_file;
using testing::TempDir;

// The fixture's frames [first, first + count) under its own hierarchy.
std::string cut_bvh(const std::filesystem::path& source, std::size_t first, std::size_t count) {
  std::istringstream in(read_file(source));
  std::string line, header, frame_time;
  std::vector<std::string> rows;
  bool motion = false;
  while (std::getline(in, line)) {
    if (!motion) {
      if (line.rfind("MOTION", 0) == 0) motion = true;
      else header += line + "\n";
    } else if (line.rfind("Frames:", 0) == 0) {
    } else if (line.rfind("Frame Time:", 0) == 0) {
      frame_time = line;
    } else if (!line.empty()) {
      rows.push_back(line);
    }
  }
  REQUIRE(first + count <= rows.size());
  std::string text = header + "MOTION\nFrames: " + std::to_string(count) + "\n" + frame_time + "\n";
  for (std::size_t i = first; i < first + count; ++i) text += rows[i] + "\n";
  return text;
}

// The CMU fixtures imported and built (the small build).
std::unique_ptr<Database> built_cmu_db(const std::filesystem::path& file) {
  auto db = open_db(file);
  REQUIRE(db->import(cmu_files(), ImportOptions{}).ok());
  REQUIRE(db->build(small_build()).ok());
  return db;
}

ClipId id_named(Database& db, const std::string& name) {
  auto clips = db.clips();
  REQUIRE(clips.ok());
  for (const ClipInfo& c : *clips)
    if (c.name == name) return c.id;
  FAIL("no clip " << name);
  return 0;
}

TEST_CASE("a subsequence query finds a stretch cut from a stored take at the seconds it was cut from") {
  TempDir dir;
  auto db = built_cmu_db(dir / "db.mocapdb");
  const ClipId take = id_named(*db, "131_02");
  auto info = db->clip(take);
  REQUIRE(info.ok());
  // The stored embedding knows where its idle-trimmed range starts (the
  // take stands still before it walks).
  REQUIRE(info->trim_begin != kUnknownTrimBegin);
  CHECK(info->trim_begin > 0);
  // 3.0-6.0 s of the 120 fps take (walking).
  const auto cut = dir / "cut.bvh";
  write_file(cut, cut_bvh(testing::fixture("cmu/bvh/131_02.bvh"), 360, 360));
  QueryInput q;
  q.file = cut;
  QueryParams p;
  p.subsequence = true;
  auto r = db->knn(q, 3, p);
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  CHECK(r->stats.path == "subsequence_scan");
  REQUIRE(!r->hits.empty());
  CHECK(r->hits[0].id == take);
  CHECK(r->hits[0].match_offset_known);
  // The query's own idle trimming and the model's 10 fps move the edges by a
  // few frames at most.
  CHECK(std::abs(r->hits[0].match_begin_seconds - 3.0) <= 0.35);
  CHECK(std::abs(r->hits[0].match_end_seconds - 6.0) <= 0.35);
  MESSAGE("cut 3.0-6.0 s found at " << r->hits[0].match_begin_seconds << "-" << r->hits[0].match_end_seconds
                                    << " s, distance " << r->hits[0].distance);
  // The scan's answer is the naive one, on every thread count.
  QueryParams naive = p;
  naive.mode = "naive";
  for (int threads : {1, 2}) {
    naive.threads = p.threads = threads;
    auto a = db->knn(q, 3, p), b = db->knn(q, 3, naive);
    REQUIRE(a.ok());
    REQUIRE(b.ok());
    CHECK(b->stats.path == "naive_subsequence_scan");
    REQUIRE(a->hits.size() == b->hits.size());
    for (std::size_t i = 0; i < a->hits.size(); ++i) {
      CHECK(a->hits[i].id == b->hits[i].id);
      CHECK(a->hits[i].distance == b->hits[i].distance);
      CHECK(a->hits[i].match_begin_seconds == b->hits[i].match_begin_seconds);
    }
  }
  // Several matches per clip: non-overlapping, best first; a range query
  // returns every match within its radius.
  p.matches_per_clip = 3;
  auto several = db->knn(q, 20, p);
  REQUIRE(several.ok());
  for (std::size_t i = 0; i < several->hits.size(); ++i) {
    if (i > 0) CHECK(several->hits[i - 1].distance <= several->hits[i].distance);
    for (std::size_t j = 0; j < i; ++j)
      if (several->hits[i].id == several->hits[j].id)
        CHECK((several->hits[i].match_end_seconds <= several->hits[j].match_begin_seconds ||
               several->hits[j].match_end_seconds <= several->hits[i].match_begin_seconds));
  }
  const double eps = several->hits[0].distance * 1.5;
  auto within = db->range(q, eps, p);
  REQUIRE(within.ok());
  CHECK(!within->hits.empty());
  for (const Hit& h : within->hits) CHECK(h.distance <= eps);
  QueryParams naive_range = p;
  naive_range.mode = "naive";
  auto within_naive = db->range(q, eps, naive_range);
  REQUIRE(within_naive.ok());
  REQUIRE(within_naive->hits.size() == within->hits.size());
  for (std::size_t i = 0; i < within->hits.size(); ++i) {
    CHECK(within->hits[i].id == within_naive->hits[i].id);
    CHECK(within->hits[i].match_begin_seconds == within_naive->hits[i].match_begin_seconds);
  }
  // A stored clip as the query: excluded, unless include_self (then it
  // matches itself whole, at distance 0).
  QueryInput self;
  self.id = take;
  p.matches_per_clip = 1;
  auto others = db->knn(self, 5, p);
  REQUIRE(others.ok());
  for (const Hit& h : others->hits) CHECK(h.id != take);
  p.include_self = true;
  auto with_self = db->knn(self, 1, p);
  REQUIRE(with_self.ok());
  REQUIRE(with_self->hits.size() == 1);
  CHECK(with_self->hits[0].id == take);
  CHECK(with_self->hits[0].distance == 0.0);
  CHECK(with_self->hits[0].match_begin_seconds == doctest::Approx(info->trim_begin / 10.0));
  CHECK(with_self->hits[0].match_end_seconds == doctest::Approx((info->trim_begin + info->embedded_frames) / 10.0));
  // Not whole-clip queries: no match seconds.
  auto whole = db->knn(q, 1, QueryParams{});
  REQUIRE(whole.ok());
  CHECK(whole->hits[0].match_begin_seconds == -1);
  CHECK_FALSE(whole->hits[0].match_offset_known);
  // A clip imported once the model exists is embedded with its trimmed
  // start too: the cut itself, stored, is its own best match, whole.
  const std::vector<std::filesystem::path> stored_cut{cut};
  auto added = db->import(stored_cut, ImportOptions{});
  REQUIRE(added.ok());
  REQUIRE(added->inserted.size() == 1);
  auto cut_info = db->clip(added->inserted[0]);
  REQUIRE(cut_info.ok());
  REQUIRE(cut_info->trim_begin != kUnknownTrimBegin);
  p.include_self = false;
  auto again = db->knn(q, 1, p);
  REQUIRE(again.ok());
  CHECK(again->hits[0].id == added->inserted[0]);
  CHECK(again->hits[0].distance == 0.0);
  CHECK(again->hits[0].match_offset_known);
  CHECK(again->hits[0].match_begin_seconds == doctest::Approx(cut_info->trim_begin / 10.0));
}

TEST_CASE("a query stretch (from / to seconds) of a stored take or a file finds itself where it was taken from") {
  TempDir dir;
  auto db = built_cmu_db(dir / "db.mocapdb");
  const ClipId take = id_named(*db, "131_02");
  auto info = db->clip(take);
  REQUIRE(info.ok());
  REQUIRE(info->trim_begin < 30);  // 3.0 s (frame 30 at 10 fps) lies inside the embedded range
  REQUIRE(info->trim_begin > 0);   // the take stands still first: a stretch from 0 is clipped
  QueryParams p;
  p.subsequence = true;
  p.include_self = true;
  QueryInput stretch;
  stretch.id = take;
  stretch.from_seconds = 3.0;
  stretch.to_seconds = 6.0;
  auto r = db->knn(stretch, 2, p);
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  CHECK(r->stats.query_frames == 30);
  CHECK(r->stats.query_from_seconds == doctest::Approx(3.0));
  CHECK(r->stats.query_to_seconds == doctest::Approx(6.0));
  REQUIRE(r->hits.size() == 2);
  CHECK(r->hits[0].id == take);
  CHECK(r->hits[0].distance == 0.0);
  CHECK(r->hits[0].match_begin_seconds == doctest::Approx(3.0));
  CHECK(r->hits[0].match_end_seconds == doctest::Approx(6.0));
  // The same stretch of the take's file (embedded as the query, the same
  // frames as the stored embedding's): found in the stored take at 0.
  QueryInput file;
  file.file = testing::fixture("cmu/bvh/131_02.bvh");
  file.from_seconds = 3.0;
  file.to_seconds = 6.0;
  auto from_file = db->knn(file, 1, p);
  REQUIRE_MESSAGE(from_file.ok(), from_file.status().ToString());
  CHECK(from_file->stats.query_frames == 30);
  REQUIRE(from_file->hits.size() == 1);
  CHECK(from_file->hits[0].id == take);
  CHECK(from_file->hits[0].distance == doctest::Approx(0.0).epsilon(1e-6));
  CHECK(from_file->hits[0].match_begin_seconds == doctest::Approx(3.0));
  // Open ends: from the start / to the end of the embedded range; a stretch
  // reaching past either is clipped to it.
  const double held_begin = info->trim_begin / 10.0, held_end = (info->trim_begin + info->embedded_frames) / 10.0;
  QueryInput open_end = stretch;
  open_end.to_seconds.reset();
  auto tail = db->knn(open_end, 1, p);
  REQUIRE(tail.ok());
  CHECK(tail->stats.query_frames == info->embedded_frames - (30 - info->trim_begin));
  CHECK(tail->stats.query_to_seconds == doctest::Approx(held_end));
  open_end.to_seconds = 1e6;
  auto past = db->knn(open_end, 1, p);
  REQUIRE(past.ok());
  CHECK(past->stats.query_frames == tail->stats.query_frames);
  QueryInput head = stretch;
  head.from_seconds = 0.0;
  auto clipped = db->knn(head, 1, p);
  REQUIRE(clipped.ok());
  CHECK(clipped->stats.query_from_seconds == doctest::Approx(held_begin));
  CHECK(clipped->stats.query_frames == 60 - info->trim_begin);
  // Whole-clip queries take the stretch too: the index and the scan agree;
  // a range query with a stretch as well.
  QueryParams exact, by_index;
  exact.mode = "exact";
  by_index.mode = "dri";
  by_index.slack = 0.9;  // loose bounds: exact on 9 clips
  auto e = db->knn(stretch, 3, exact), d = db->knn(stretch, 3, by_index);
  REQUIRE(e.ok());
  REQUIRE_MESSAGE(d.ok(), d.status().ToString());
  CHECK(e->stats.query_frames == 30);
  REQUIRE(e->hits.size() == 3);
  REQUIRE(d->hits.size() == 3);
  for (std::size_t i = 0; i < 3; ++i) CHECK(d->hits[i].id == e->hits[i].id);
  CHECK(e->hits[0].id != take);  // excluded without include_self
  auto within = db->range(stretch, r->hits[1].distance, p);
  REQUIRE(within.ok());
  CHECK(within->hits.size() >= 2);
  // Refused: empty, reversed, outside the embedded frames (also with an open
  // end, naming the embedded range), negative, huge, not finite.
  const auto refused = [&](std::optional<double> from, std::optional<double> to) {
    QueryInput bad = stretch;
    bad.from_seconds = from;
    bad.to_seconds = to;
    auto got = db->knn(bad, 1, p);
    CHECK(got.status().IsInvalidArgument());
    return got.status().ToString();
  };
  CHECK(refused(6.0, 3.0).find("empty") != std::string::npos);
  refused(3.0, 3.0);
  refused(3.0, 3.04);  // rounds to the same frame
  CHECK(refused(500.0, 600.0).find("embedded frames") != std::string::npos);
  CHECK(refused(500.0, std::nullopt).find("embedded frames (") != std::string::npos);
  CHECK(refused(std::nullopt, held_begin - 0.1).find("embedded frames (") != std::string::npos);
  CHECK(refused(-0.5, 6.0).find("[0, ") != std::string::npos);
  refused(1e300, std::nullopt);
  refused(std::nan(""), 6.0);
  refused(3.0, std::numeric_limits<double>::infinity());
  refused(-std::numeric_limits<double>::infinity(), std::nullopt);
  // A file's stretch outside its embedded frames is refused the same way.
  file.from_seconds = 400.0;
  file.to_seconds.reset();
  CHECK(db->knn(file, 1, p).status().IsInvalidArgument());
}

TEST_CASE("a match's seconds given back as a query stretch select that match, at 10, 12.5 and 30 fps") {
  for (double fps : {10.0, 12.5, 30.0}) {
    CAPTURE(fps);
    TempDir dir;
    auto db = open_db(dir / "db.mocapdb");
    REQUIRE(db->import(cmu_files(), ImportOptions{}).ok());
    BuildOptions b = small_build();
    b.fps = fps;
    REQUIRE(db->build(b).ok());
    QueryParams p;
    p.subsequence = true;
    p.include_self = true;
    p.matches_per_clip = 3;
    QueryInput q;
    q.id = id_named(*db, "131_01");
    q.from_seconds = 2.0;
    q.to_seconds = 3.5;
    auto r = db->knn(q, 20, p);
    REQUIRE(r.ok());
    REQUIRE(r->hits.size() >= 10);
    for (const Hit& h : r->hits) {
      QueryInput back;
      back.id = h.id;
      back.from_seconds = h.match_begin_seconds;
      back.to_seconds = h.match_end_seconds;
      auto again = db->knn(back, 1, p);
      REQUIRE(again.ok());
      CHECK(again->stats.query_from_seconds == h.match_begin_seconds);
      CHECK(again->stats.query_to_seconds == h.match_end_seconds);
      REQUIRE(again->hits.size() == 1);
      CHECK(again->hits[0].id == h.id);
      CHECK(again->hits[0].distance == 0.0);
      CHECK(again->hits[0].match_begin_seconds == h.match_begin_seconds);
      CHECK(again->hits[0].match_end_seconds == h.match_end_seconds);
    }
  }
}

TEST_CASE("query --from / --to: echoed in the query, the stretch used in the stats; bad values are usage errors") {
  TempDir dir;
  ClipId take = 0;
  {
    auto db = built_cmu_db(dir / "db.mocapdb");
    take = id_named(*db, "131_02");
  }
  std::string out;
  REQUIRE(run_cli(dir.path(), {"query", "db.mocapdb", "--id", std::to_string(take), "--from", "3", "--to", "6",
                               "--subsequence", "--include-self", "--k", "1", "--json"},
                  out) == 0);
  const auto j = nlohmann::json::parse(out.substr(0, out.find('\n')));
  CHECK(j["query"]["from"] == 3.0);
  CHECK(j["query"]["to"] == 6.0);
  CHECK(j["stats"]["query_from_seconds"] == 3.0);
  CHECK(j["stats"]["query_to_seconds"] == 6.0);
  CHECK(j["stats"]["query_frames"] == 30);
  CHECK(j["hits"][0]["match"]["begin_seconds"] == 3.0);
  REQUIRE(run_cli(dir.path(), {"query", "db.mocapdb", "--id", std::to_string(take), "--from", "3", "--k", "1"}, out) ==
          0);
  CHECK(out.find("stretch 3.00-") != std::string::npos);
  std::string err;
  CHECK(run_cli(dir.path(), {"query", "db.mocapdb", "--id", std::to_string(take), "--from", "6", "--to", "3", "--k", "1"},
                out, &err) == 2);
  CHECK(err.find("--from must come before --to") != std::string::npos);
  CHECK(run_cli(dir.path(), {"query", "db.mocapdb", "--id", std::to_string(take), "--from=-2", "--k", "1"}, out, &err) ==
        2);
  CHECK(err.find("seconds must be a number in [0, 1e9]") != std::string::npos);
  CHECK(run_cli(dir.path(), {"query", "db.mocapdb", "--id", std::to_string(take), "--from", "500", "--k", "1"}, out,
                &err) == 1);
  CHECK(err.find("embedded frames (") != std::string::npos);
}

TEST_CASE("subsequence queries refuse the index modes, other distances, hub weights and zero matches per clip") {
  TempDir dir;
  auto db = built_cmu_db(dir / "db.mocapdb");
  QueryInput q;
  q.id = id_named(*db, "131_01");
  const auto refused = [&](auto change) {
    QueryParams p;
    p.subsequence = true;
    change(p);
    auto r = db->knn(q, 3, p);
    CHECK(r.status().IsInvalidArgument());
    return r.status().ToString();
  };
  CHECK(refused([](QueryParams& p) { p.mode = "dri"; }).find("exact scan") != std::string::npos);
  refused([](QueryParams& p) { p.mode = "one_way"; });
  CHECK(refused([](QueryParams& p) { p.distance = "erp"; }).find("DTW") != std::string::npos);
  refused([](QueryParams& p) { p.hub_weight = 0.2; });
  refused([](QueryParams& p) { p.matches_per_clip = 0; });
  CHECK(refused([](QueryParams& p) { p.band = 0.1; }).find("do not apply") != std::string::npos);
  refused([](QueryParams& p) { p.erp_weight = 0; });
  refused([](QueryParams& p) { p.slack = 0.2; });
  // The distance named as the database's own is fine.
  QueryParams dtw;
  dtw.subsequence = true;
  dtw.distance = "dtw";
  CHECK(db->knn(q, 3, dtw).ok());
}

TEST_CASE("an embedding record keeps its trimmed start; one written before the field reads as unknown") {
  db::FramesRec rec;
  rec.frames = 2;
  rec.dims = 1;
  rec.model_version = 1;
  rec.values = {1.f, 2.f};
  auto unknown = db::decode_embedding(db::encode_embedding(rec), "embeddings/1");
  REQUIRE(unknown.ok());
  CHECK(unknown->trim_begin == kUnknownTrimBegin);
  rec.trim_begin = 0;
  auto zero = db::decode_embedding(db::encode_embedding(rec), "embeddings/1");
  REQUIRE(zero.ok());
  CHECK(zero->trim_begin == 0);
  rec.trim_begin = 17;
  auto some = db::decode_embedding(db::encode_embedding(rec), "embeddings/1");
  REQUIRE(some.ok());
  CHECK(some->trim_begin == 17);
}

TEST_CASE("eval --subsequence scores subsequence queries against their brute-force ranking") {
  TempDir dir;
  {
    auto db = open_db(dir / "db.mocapdb");
    REQUIRE(db->import(cmu_files(), ImportOptions{}).ok());
    auto clips = db->clips();
    REQUIRE(clips.ok());
    REQUIRE(db->write([&](WriteBatch& batch) {
                 for (const ClipInfo& c : *clips) MOCAPDB_RETURN_IF_ERROR(batch.set_tag(c.id, "content", c.format));
                 return Status::OK();
               })
                .ok());
    REQUIRE(db->build(small_build()).ok());
  }
  auto db = open_db(dir / "db.mocapdb");
  auto clips = db->clips();
  REQUIRE(clips.ok());
  std::map<ClipId, std::string> content;
  for (const ClipInfo& c : *clips) content[c.id] = c.format;
  // Brute force: each clip as a naive subsequence query against all others
  // (a relevant clip shorter than half the query has no match: not found).
  const std::size_t k = 3;
  double p1 = 0, pk = 0, rp_sum = 0, ap_sum = 0;
  std::size_t queries = 0, cut_short = 0;
  for (const ClipInfo& query : *clips) {
    std::size_t relevant = 0;
    for (const ClipInfo& c : *clips) relevant += c.id != query.id && content[c.id] == content[query.id];
    if (relevant == 0) continue;
    QueryInput q;
    q.id = query.id;
    QueryParams p;
    p.subsequence = true;
    p.mode = "naive";
    auto all = db->knn(q, clips->size(), p);
    REQUIRE(all.ok());
    ++queries;
    cut_short += all->hits.size() < relevant;
    std::size_t seen_relevant = 0;
    double ap = 0, rp = 0;
    for (std::size_t i = 0; i < all->hits.size(); ++i) {
      const bool rel = content[all->hits[i].id] == content[query.id];
      if (i == 0) p1 += rel;
      if (i < k) pk += rel;
      if (i < relevant) rp += rel;
      if (rel) ap += static_cast<double>(++seen_relevant) / static_cast<double>(i + 1);
    }
    rp_sum += rp / static_cast<double>(relevant);
    ap_sum += ap / static_cast<double>(relevant);
  }
  REQUIRE(queries == clips->size());
  // Some queries rank fewer clips than they have relevant ones (lambada's
  // 18 s against 2 s clips): R-precision must count what they found.
  REQUIRE(cut_short > 0);
  EvalOptions eo;
  eo.tag = "content";
  eo.k = k;
  eo.params.subsequence = true;
  auto ev = db->evaluate(eo);
  REQUIRE_MESSAGE(ev.ok(), ev.status().ToString());
  CHECK(ev->path == "subsequence_scan");
  CHECK(ev->overall.queries == queries);
  CHECK(ev->overall.precision_at_1 == doctest::Approx(p1 / static_cast<double>(queries)));
  CHECK(ev->overall.precision_at_k == doctest::Approx(pk / static_cast<double>(queries * k)));
  CHECK(ev->overall.r_precision == doctest::Approx(rp_sum / static_cast<double>(queries)));
  CHECK(ev->overall.mean_average_precision == doctest::Approx(ap_sum / static_cast<double>(queries)));
  CHECK(ev->recall_vs_exact == doctest::Approx(1.0));
  // The whole-clip evaluation ranks by another distance.
  EvalOptions whole = eo;
  whole.params.subsequence = false;
  auto ew = db->evaluate(whole);
  REQUIRE(ew.ok());
  CHECK(ew->path != "subsequence_scan");
  CHECK(ew->overall.mean_average_precision != doctest::Approx(ev->overall.mean_average_precision).epsilon(1e-9));
  // One match per clip only; what a subsequence query refuses, eval refuses.
  EvalOptions bad = eo;
  bad.params.matches_per_clip = 2;
  CHECK(db->evaluate(bad).status().IsInvalidArgument());
  bad = eo;
  bad.params.mode = "dri";
  CHECK(db->evaluate(bad).status().IsInvalidArgument());
  // The CLI: the same scores, and "subsequence" in its JSON.
  db.reset();
  std::string out;
  REQUIRE(run_cli(dir.path(), {"eval", "db.mocapdb", "--k", "3", "--subsequence", "--json"}, out) == 0);
  const auto j = nlohmann::json::parse(out.substr(0, out.find('\n')));
  CHECK(j["subsequence"] == true);
  CHECK(j["path"] == "subsequence_scan");
  CHECK(j["overall"]["precision_at_1"].get<double>() == doctest::Approx(ev->overall.precision_at_1));
  CHECK(j["overall"]["map"].get<double>() == doctest::Approx(ev->overall.mean_average_precision));
}

TEST_CASE("query --subsequence prints the matched seconds; --json gives them as \"match\"") {
  TempDir dir;
  {
    auto db = open_db(dir / "db.mocapdb");
    REQUIRE(db->import(cmu_files(), ImportOptions{}).ok());
    REQUIRE(db->build(small_build()).ok());
  }
  const auto cut = dir / "cut.bvh";
  write_file(cut, cut_bvh(testing::fixture("cmu/bvh/131_02.bvh"), 360, 360));
  std::string out;
  REQUIRE(run_cli(dir.path(), {"query", "db.mocapdb", cut.string(), "--k", "2", "--subsequence", "--json"}, out) == 0);
  const auto j = nlohmann::json::parse(out.substr(0, out.find('\n')));
  CHECK(j["stats"]["path"] == "subsequence_scan");
  REQUIRE(j["hits"].size() == 2);
  CHECK(j["hits"][0]["name"] == "131_02");
  CHECK(std::abs(j["hits"][0]["match"]["begin_seconds"].get<double>() - 3.0) <= 0.35);
  CHECK(j["hits"][0]["match"]["offset_known"] == true);
  // ls --json gives each clip's trimmed start (frames at the model's rate).
  REQUIRE(run_cli(dir.path(), {"ls", "db.mocapdb", "--json"}, out) == 0);
  std::istringstream lines(out);
  std::string line;
  int listed = 0;
  while (std::getline(lines, line)) {
    if (line.empty()) continue;
    const auto clip = nlohmann::json::parse(line);
    CHECK(clip["trim_begin"].is_number_unsigned());
    ++listed;
  }
  CHECK(listed == static_cast<int>(cmu_files().size()));
  REQUIRE(run_cli(dir.path(), {"query", "db.mocapdb", cut.string(), "--k", "1", "--subsequence"}, out) == 0);
  CHECK(out.find(" s ") != std::string::npos);
  CHECK(out.find("subsequence_scan") != std::string::npos);
  CHECK(run_cli(dir.path(), {"query", "db.mocapdb", cut.string(), "--k", "1", "--matches-per-clip", "2"}, out) == 2);
  CHECK(run_cli(dir.path(), {"query", "db.mocapdb", cut.string(), "--k", "1", "--matches-per-clip", "1"}, out) == 2);
  CHECK(run_cli(dir.path(), {"query", "db.mocapdb", cut.string(), "--k", "1", "--subsequence", "--matches-per-clip", "0"},
                out) == 2);
  CHECK(run_cli(dir.path(), {"query", "db.mocapdb", cut.string(), "--k", "1", "--subsequence", "--mode", "dri"}, out) ==
        1);
}

}  // namespace
}  // namespace mocapdb
