// The database end to end on the bundled CMU fixtures: import, build, query,
// verify, export, remove, strict imports and bad input.
#include <doctest/doctest.h>

#include <sys/stat.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iterator>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <span>
#include <sstream>
#include <tuple>

#include "db_test_util.h"
#include "engine/db/records.h"
#include "engine/db/tables.h"
#include "engine/features/features.h"
#include "engine/io/bvh_reader.h"
#include "engine/skeleton/joint_mapping.h"
#include "mocapdb/database.h"
#include "storage/env.h"
#include "storage/keys.h"
#include "test_support.h"

using namespace mocapdb;
using mocapdb::testing::TempDir;
using mocapdb::testing::fixture;

namespace {

std::vector<std::filesystem::path> cmu_files() {
  std::vector<std::filesystem::path> files;
  for (const auto& e : std::filesystem::recursive_directory_iterator(fixture("cmu"))) {
    auto ext = e.path().extension().string();
    if (ext == ".bvh" || ext == ".amc") files.push_back(e.path());
  }
  std::sort(files.begin(), files.end());
  return files;
}

std::unique_ptr<Database> open_db(const std::filesystem::path& file, bool read_only = false) {
  Options o;
  o.no_sync = true;
  o.read_only = read_only;
  auto db = Database::open(file, o);
  REQUIRE_MESSAGE(db.ok(), db.status().ToString());
  return std::move(db).value();
}

BuildOptions small_build() {
  BuildOptions b;
  b.sample_frames = 600;
  b.references = 4;
  b.per_clip_refs = 2;
  return b;
}

// meta/"format" as `dump meta` prints its value, e.g. {"version":3}.
std::string meta_format(Database& db) {
  std::string f;
  REQUIRE(db.dump(DumpOptions{"meta", false}, [&](std::string_view line) {
               auto j = nlohmann::json::parse(line);
               if (j["key"] == "format") f = j["value"].dump();
             }).ok());
  return f;
}

// The newest model record, as `dump models` prints it.
nlohmann::json last_model_json(Database& db) {
  std::string last;
  REQUIRE(db.dump(DumpOptions{"models", false}, [&](std::string_view line) { last = std::string(line); }).ok());
  return nlohmann::json::parse(last)["value"];
}

}  // namespace

TEST_CASE("import the CMU fixtures, build, query, verify, export") {
  TempDir dir;
  auto db = open_db(dir / "db.mocapdb");
  auto files = cmu_files();
  REQUIRE(files.size() == 9);  // 3 BVH + 6 AMC
  ImportOptions io;
  io.tags.fixed["source"] = "cmu";
  io.tags.name_pattern = "{subject}_{take}";
  auto report = db->import(files, io);
  REQUIRE_MESSAGE(report.ok(), report.status().ToString());
  CHECK(report->inserted.size() == 9);
  CHECK(report->failures.empty());

  auto clips = db->clips();
  REQUIRE(clips.ok());
  CHECK(clips->size() == 9);
  auto bvh_clips = db->clips({{"subject", "131"}});
  REQUIRE(bvh_clips.ok());
  CHECK(bvh_clips->size() == 3);
  for (const auto& c : *clips) {
    CHECK(c.tags.at("source") == "cmu");
    CHECK(c.height_m > 1.3);
    CHECK(c.height_m < 2.2);
  }

  // Re-import is detected by checksum and changes nothing.
  auto again = db->import(files, io);
  REQUIRE(again.ok());
  CHECK(again->inserted.empty());
  CHECK(again->duplicates.size() == 9);

  // Queries need a model.
  QueryInput q;
  q.id = (*clips)[0].id;
  CHECK(db->knn(q, 3, {}).status().code() == Status::Code::kFailedPrecondition);

  auto built = db->build(small_build());
  REQUIRE_MESSAGE(built.ok(), built.status().ToString());
  CHECK(built->model_version == 1);
  CHECK(built->clips_embedded == 9);

  auto v = db->verify();
  REQUIRE(v.ok());
  CHECK_MESSAGE(v->ok(), (v->problems.empty() ? "" : v->problems.front()));

  // k-NN by id excludes the query; exact and the index agree on the nearest.
  QueryParams exact;
  exact.mode = "exact";
  auto r = db->knn(q, 3, exact);
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  REQUIRE(r->hits.size() == 3);
  for (const auto& h : r->hits) CHECK(h.id != q.id);
  CHECK(std::is_sorted(r->hits.begin(), r->hits.end(),
                       [](const Hit& a, const Hit& b) { return a.distance < b.distance; }));

  // A query by file (not stored) embeds through the extension: querying with
  // a stored clip's own file finds that clip at distance ~0.
  QueryInput by_file;
  by_file.file = fixture("cmu/bvh/131_02.bvh");
  auto rf = db->knn(by_file, 1, exact);
  REQUIRE_MESSAGE(rf.ok(), rf.status().ToString());
  REQUIRE(rf->hits.size() == 1);
  CHECK(rf->hits[0].name == "131_02");
  CHECK(rf->hits[0].distance < 1e-3);
  // Timing stats: the first query after the build loaded the search state;
  // the next one found it cached and spent its time embedding the file.
  CHECK(r->stats.seconds_load > rf->stats.seconds_load);
  CHECK(r->stats.seconds_load + r->stats.seconds_embed + r->stats.seconds_search <= r->stats.seconds_total + 1e-9);
  CHECK(rf->stats.seconds_embed > rf->stats.seconds_load);
  CHECK(rf->stats.seconds_load + rf->stats.seconds_embed + rf->stats.seconds_search <= rf->stats.seconds_total + 1e-9);

  // Export reproduces the stored motion.
  auto text = db->export_bvh(bvh_clips->front().id);
  REQUIRE_MESSAGE(text.ok(), text.status().ToString());
  CHECK(text->rfind("HIERARCHY", 0) == 0);

  // Remove: gone everywhere, verify still clean.
  REQUIRE(db->remove(bvh_clips->front().id).ok());
  CHECK(db->clip(bvh_clips->front().id).status().IsNotFound());
  auto v2 = db->verify();
  REQUIRE(v2.ok());
  CHECK_MESSAGE(v2->ok(), (v2->problems.empty() ? "" : v2->problems.front()));

  // Incremental: re-importing the removed file embeds and indexes it in the same transaction.
  std::vector<std::filesystem::path> one{bvh_clips->front().source};
  auto re = db->import(one, io);
  REQUIRE(re.ok());
  CHECK(re->inserted.size() == 1);
  CHECK(re->embedded == 1);
  CHECK(re->indexed == 1);
  auto v3 = db->verify();
  REQUIRE(v3.ok());
  CHECK_MESSAGE(v3->ok(), (v3->problems.empty() ? "" : v3->problems.front()));
}

TEST_CASE("bad files are skipped with file and line; strict import leaves the database unchanged") {
  TempDir dir;
  auto db = open_db(dir / "db.mocapdb");
  std::vector<std::filesystem::path> files{fixture("cmu/bvh/131_01.bvh"), fixture("bad/not_a_number.bvh"),
                                           fixture("bad/empty.bvh")};
  ImportOptions strict;
  strict.strict = true;
  auto r = db->import(files, strict);
  CHECK_FALSE(r.ok());
  CHECK(r.status().message().find("not_a_number.bvh:") != std::string::npos);
  auto none = db->clips();
  REQUIRE(none.ok());
  CHECK(none->empty());

  auto lenient = db->import(files, ImportOptions{});
  REQUIRE(lenient.ok());
  CHECK(lenient->inserted.size() == 1);
  REQUIRE(lenient->failures.size() == 2);
  for (const auto& f : lenient->failures) CHECK(f.error.find(std::filesystem::path(f.file).filename().string()) != std::string::npos);
}

TEST_CASE("a read-only open cannot write; a missing file is NotFound") {
  TempDir dir;
  { auto db = open_db(dir / "db.mocapdb"); }
  auto ro = open_db(dir / "db.mocapdb", true);
  auto r = ro->import(cmu_files(), ImportOptions{});
  CHECK_FALSE(r.ok());
  Options o;
  o.create_if_missing = false;
  CHECK(Database::open(dir / "missing.mocapdb", o).status().IsNotFound());
}

TEST_CASE("write() is all or nothing") {
  TempDir dir;
  auto db = open_db(dir / "db.mocapdb");
  Status s = db->write([&](WriteBatch& b) -> Status {
    auto id = b.insert_file(fixture("cmu/bvh/131_01.bvh"), ImportOptions{});
    if (!id.ok()) return id.status();
    return Status::Aborted("caller changed its mind");
  });
  CHECK(s.code() == Status::Code::kAborted);
  auto clips = db->clips();
  REQUIRE(clips.ok());
  CHECK(clips->empty());
}

TEST_CASE("a write called inside write()'s callback is refused, not a deadlock") {
  TempDir dir;
  auto db = open_db(dir / "db.mocapdb");
  REQUIRE(db->import(cmu_files(), ImportOptions{}).ok());
  auto clips = db->clips();
  REQUIRE(clips.ok());
  const ClipId id = clips->front().id;
  Status inner;
  Status outer = db->write([&](WriteBatch& b) -> Status {
    inner = db->remove(id);
    return b.set_tag(id, "kind", "kept");
  });
  REQUIRE_MESSAGE(outer.ok(), outer.ToString());
  CHECK(inner.code() == Status::Code::kFailedPrecondition);
  CHECK(inner.message().find("inside write()'s callback") != std::string::npos);
  auto clip = db->clip(id);
  REQUIRE(clip.ok());  // the refused remove removed nothing
  CHECK(clip->tags.at("kind") == "kept");
  CHECK(db->remove(id).ok());  // and the next write on this thread works
  // A write of another database inside the callback leaves this one's mark in place.
  auto other = open_db(dir / "other.mocapdb");
  Status nested_other, after_other;
  REQUIRE(db->write([&](WriteBatch&) -> Status {
              nested_other = other->write([](WriteBatch&) { return Status::OK(); });
              after_other = db->remove(clips->back().id);
              return Status::OK();
            })
              .ok());
  CHECK(nested_other.ok());
  CHECK(after_other.code() == Status::Code::kFailedPrecondition);  // before: a second lock of write_mu_, a deadlock
  // A -> B -> A: the innermost write of A is refused too.
  Status innermost;
  REQUIRE(db->write([&](WriteBatch&) -> Status {
              return other->write([&](WriteBatch&) -> Status {
                innermost = db->remove(clips->back().id);
                return Status::OK();
              });
            })
              .ok());
  CHECK(innermost.code() == Status::Code::kFailedPrecondition);
}

TEST_CASE("a tag value too long for the tag table fails its clip before anything of it is written") {
  TempDir dir;
  auto db = open_db(dir / "db.mocapdb");
  std::ifstream in(fixture("cmu/bvh/131_01.bvh"), std::ios::binary);
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  ImportOptions io;
  io.tags.name_pattern = "{take}";
  Status s = db->write([&](WriteBatch& b) -> Status {
    auto r = b.insert_bvh_text(text, std::string(300, 't') + ".bvh", io);
    CHECK(r.status().IsInvalidArgument());
    CHECK(r.status().message().find("tag 'take': value of 300 bytes (at most 256)") != std::string::npos);
    auto ok = b.insert_bvh_text(text, "short.bvh", io);  // the caller goes on: nothing of the first was written
    return ok.status();
  });
  REQUIRE_MESSAGE(s.ok(), s.ToString());
  auto clips = db->clips();
  REQUIRE(clips.ok());
  REQUIRE(clips->size() == 1);
  CHECK(clips->front().tags.at("take") == "short");
  CHECK(db->write([&](WriteBatch& b) { return b.set_tag(clips->front().id, "take", std::string(257, 'x')); })
            .IsInvalidArgument());
  auto v = db->verify();
  REQUIRE(v.ok());
  CHECK(v->ok());
  CHECK(db->clip(clips->front().id)->tags.at("take") == "short");
}

TEST_CASE("build --method pca and raw store a model that queries and survives a reopen") {
  TempDir dir;
  auto path = dir / "db.mocapdb";
  {
    auto db = open_db(path);
    REQUIRE(db->import(cmu_files(), ImportOptions{}).ok());
    BuildOptions b = small_build();
    b.method = "pca";
    auto built = db->build(b);
    REQUIRE_MESSAGE(built.ok(), built.status().ToString());
  }
  auto db = open_db(path, true);
  QueryInput q;
  q.file = fixture("cmu/bvh/131_03.bvh");
  QueryParams exact;
  exact.mode = "exact";
  auto r = db->knn(q, 1, exact);
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  REQUIRE(r->hits.size() == 1);
  CHECK(r->hits[0].name == "131_03");
  CHECK(r->hits[0].distance < 1e-3);
  auto v = db->verify();
  REQUIRE(v.ok());
  CHECK(v->ok());
}

namespace {
// A clip of the median length, well inside the lengths auto sends to the index.
ClipId median_length_clip(Database& db) {
  auto clips = db.clips();
  REQUIRE(clips.ok());
  std::vector<ClipInfo> by_length = *clips;
  std::sort(by_length.begin(), by_length.end(),
            [](const ClipInfo& x, const ClipInfo& y) { return x.embedded_frames < y.embedded_frames; });
  return by_length[by_length.size() / 2].id;
}
}  // namespace

TEST_CASE("a build under another distance or band rebuilds the index, so queries keep it") {
  TempDir dir;
  auto db = open_db(dir / "db.mocapdb");
  REQUIRE(db->import(cmu_files(), ImportOptions{}).ok());
  BuildOptions b = small_build();
  b.band = 0.2;
  auto first = db->build(b);
  REQUIRE(first.ok());
  QueryInput q;
  q.id = median_length_clip(*db);
  QueryParams dri;
  dri.mode = "dri";
  REQUIRE(db->knn(q, 3, dri).ok());
  auto same = db->build(b);  // nothing changed: the index stays
  REQUIRE(same.ok());
  CHECK(same->index_version == 0);
  b.band = 0.1;  // as a plain `mocapdb build` after the default changed
  auto again = db->build(b);
  REQUIRE_MESSAGE(again.ok(), again.status().ToString());
  CHECK(again->index_version == first->index_version + 1);
  auto r = db->knn(q, 3, {});
  REQUIRE(r.ok());
  CHECK(r->stats.path == "dri");
  b.distance = "erp";
  auto erp = db->build(b);
  REQUIRE(erp.ok());
  CHECK(erp->index_version == first->index_version + 2);
  auto re = db->knn(q, 3, dri);
  REQUIRE_MESSAGE(re.ok(), re.status().ToString());
  b.band = 0.2;  // ERP is never banded: its index stays
  auto erp_band = db->build(b);
  REQUIRE(erp_band.ok());
  CHECK(erp_band->index_version == 0);
  auto v = db->verify();
  REQUIRE(v.ok());
  CHECK_MESSAGE(v->ok(), (v->problems.empty() ? "" : v->problems.front()));
}

TEST_CASE("DTW's ERP term: another weight rebuilds the index; a query's own weight is answered by the scan, exactly") {
  TempDir dir;
  auto db = open_db(dir / "db.mocapdb");
  REQUIRE(db->import(cmu_files(), ImportOptions{}).ok());
  BuildOptions b = small_build();
  b.erp_weight = 0;
  auto plain = db->build(b);
  REQUIRE(plain.ok());
  CHECK(plain->erp_scale == 0.0);
  QueryInput q;
  q.id = median_length_clip(*db);
  QueryParams exact, with_term;
  exact.mode = "exact";
  with_term.erp_weight = 0.5;
  auto refused = db->knn(q, 3, with_term);  // no scale measured: a clear error, not a silent plain DTW
  REQUIRE(refused.status().IsInvalidArgument());
  CHECK(refused.status().ToString().find("--erp-weight") != std::string::npos);
  auto plain_truth = db->knn(q, 5, exact);
  REQUIRE(plain_truth.ok());
  b.erp_weight = 0.5;
  auto fused = db->build(b);
  REQUIRE(fused.ok());
  CHECK(fused->index_version == plain->index_version + 1);  // the model is kept, the index is not
  CHECK(fused->erp_scale > 0);
  auto on_index = db->knn(q, 5, {});
  REQUIRE(on_index.ok());
  CHECK(on_index->stats.path == "dri");
  auto fused_truth = db->knn(q, 5, exact);
  REQUIRE(fused_truth.ok());
  REQUIRE(fused_truth->hits.size() == 5);
  // Every distance is the plain DTW plus the term: larger than plain DTW's.
  CHECK(fused_truth->hits[0].distance > plain_truth->hits[0].distance);
  QueryParams as_plain;
  as_plain.erp_weight = 0;  // plain DTW on demand: the index was measured under the term, so the scan answers
  auto back = db->knn(q, 5, as_plain);
  REQUIRE(back.ok());
  CHECK(back->stats.path == "exact_scan");
  REQUIRE(back->hits.size() == plain_truth->hits.size());
  for (std::size_t i = 0; i < back->hits.size(); ++i) {
    CHECK(back->hits[i].id == plain_truth->hits[i].id);
    CHECK(back->hits[i].distance == plain_truth->hits[i].distance);
  }
  QueryParams dri = as_plain;
  dri.mode = "dri";
  CHECK_FALSE(db->knn(q, 5, dri).ok());  // the index cannot answer another distance
  QueryParams negative;
  negative.erp_weight = -2;
  CHECK(db->knn(q, 5, negative).status().IsInvalidArgument());
  b.erp_weight = -1;
  CHECK(db->build(b).status().IsInvalidArgument());
  auto v = db->verify();
  REQUIRE(v.ok());
  CHECK_MESSAGE(v->ok(), (v->problems.empty() ? "" : v->problems.front()));
}

TEST_CASE("build rejects impossible parameters with clear errors") {
  TempDir dir;
  auto db = open_db(dir / "db.mocapdb");
  CHECK(db->build(small_build()).status().code() == Status::Code::kFailedPrecondition);  // empty database
  REQUIRE(db->import(cmu_files(), ImportOptions{}).ok());
  BuildOptions b = small_build();
  b.method = "isomap";
  b.sample_frames = 1000000;
  CHECK(db->build(b).status().IsInvalidArgument());
  b = small_build();
  b.method = "isomap";
  b.neighbors = 0;
  CHECK(db->build(b).status().IsInvalidArgument());
  b = small_build();
  b.method = "tsne";
  CHECK(db->build(b).status().IsInvalidArgument());
  b = small_build();
  b.distance = "cosine";
  CHECK(db->build(b).status().IsInvalidArgument());
  // Bounds that keep a stored Isomap model within one record: refused
  // before any feature is computed, naming the option.
  b = small_build();
  b.method = "isomap";
  b.sample_frames = 20000;
  Status many = db->build(b).status();
  CHECK(many.IsInvalidArgument());
  CHECK(many.message().find("--sample-frames must be at most 16384") != std::string::npos);
  b = small_build();
  b.dims = 5000;
  Status wide = db->build(b).status();
  CHECK(wide.IsInvalidArgument());
  CHECK(wide.message().find("--dims") != std::string::npos);
}

TEST_CASE("insert_bvh_text stores in-memory motion like a file, embeds and indexes it, and names bad text") {
  TempDir dir;
  auto db = open_db(dir / "db.mocapdb");
  auto files = cmu_files();
  REQUIRE(db->import(files, ImportOptions{}).ok());
  REQUIRE(db->build(small_build()).ok());
  auto clips = db->clips();
  REQUIRE(clips.ok());
  const ClipInfo& src = clips->front();
  auto text = db->export_bvh(src.id);
  REQUIRE(text.ok());
  // One byte more: new content (an identical text would be AlreadyExists
  // when the source clip was itself imported from this BVH).
  std::string changed = *text + "\n";
  ImportOptions io;
  io.tags.fixed["origin"] = "memory";
  ClipId id = 0;
  Status s = db->write([&](WriteBatch& b) -> Status {
    auto got = b.insert_bvh_text(changed, "generated/take_7.bvh", io);
    if (!got.ok()) return got.status();
    id = *got;
    return Status::OK();
  });
  REQUIRE_MESSAGE(s.ok(), s.ToString());
  auto info = db->clip(id);
  REQUIRE(info.ok());
  CHECK(info->name == "take_7");
  CHECK(info->source == "generated/take_7.bvh");
  CHECK(info->tags.at("origin") == "memory");
  CHECK(info->model_version != 0);  // embedded in the insert's transaction
  CHECK(info->frames == src.frames);
  // It is indexed: a DRI query by its id finds the clip it was exported from first.
  QueryInput q;
  q.id = id;
  QueryParams p;
  p.mode = "dri";
  auto r = db->knn(q, 1, p);
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  REQUIRE(r->hits.size() == 1);
  CHECK(r->hits[0].id == src.id);
  auto v = db->verify();
  REQUIRE(v.ok());
  CHECK_MESSAGE(v->ok(), (v->problems.empty() ? "" : v->problems[0]));
  // Bad text: error names the given name and line; nothing is stored.
  const auto before = db->clips()->size();
  s = db->write([&](WriteBatch& b) -> Status {
    return b.insert_bvh_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n", "broken.bvh", io).status();
  });
  CHECK(s.IsInvalidArgument());
  CHECK_MESSAGE(s.ToString().find("broken.bvh:5: unexpected end of file") != std::string::npos, s.ToString());
  CHECK(db->clips()->size() == before);
}

namespace {

using Rename = std::pair<const char*, const char*>;

// 131_01.bvh with its joints renamed (`renames`, then `prefix` before every
// joint name), imported beside the original; checks that the renamed clip is
// mapped by `convention` onto the same joints (the same motion: distance 0)
// and exports under its own names.
std::filesystem::path write_renamed_clip(const std::filesystem::path& dir, std::span<const Rename> renames,
                                         const std::string& prefix) {
  const auto source = fixture("cmu/bvh/131_01.bvh");
  std::string text;
  {
    std::ifstream in(source, std::ios::binary);
    text.assign(std::istreambuf_iterator<char>(in), {});
  }
  std::erase(text, '\r');  // the fixture mixes CRLF and LF lines
  for (const char* kw : {"ROOT ", "JOINT "}) {
    for (std::size_t at = text.find(kw); at != std::string::npos; at = text.find(kw, at + 1)) {
      const std::size_t begin = at + std::string_view(kw).size(), end = text.find('\n', begin);
      std::string name = text.substr(begin, end - begin);
      for (const auto& [from, to] : renames) {
        if (name == from) name = to;
      }
      text.replace(begin, end - begin, prefix + name);
    }
  }
  const auto renamed = dir / "renamed_131_01.bvh";
  std::ofstream(renamed, std::ios::binary) << text;
  return renamed;
}

void check_renamed_clip_is_the_same_motion(std::span<const Rename> renames, const std::string& prefix,
                                           const std::string& convention, const std::string& exported_line) {
  TempDir dir;
  auto db = open_db(dir / "db.mocapdb");
  const auto source = fixture("cmu/bvh/131_01.bvh");
  const auto renamed = write_renamed_clip(dir.path(), renames, prefix);
  {
    std::ifstream in(renamed, std::ios::binary);
    const std::string text(std::istreambuf_iterator<char>(in), {});
    REQUIRE_MESSAGE(text.find(exported_line) != std::string::npos, exported_line);
  }
  const std::filesystem::path files[] = {source, renamed};
  auto rep = db->import(files, ImportOptions{});
  REQUIRE_MESSAGE(rep.ok(), rep.status().ToString());
  REQUIRE(rep->inserted.size() == 2);
  REQUIRE(db->build(small_build()).ok());
  auto original = db->clip(rep->inserted[0]), other = db->clip(rep->inserted[1]);
  REQUIRE(original.ok());
  REQUIRE(other.ok());
  CHECK(original->convention == "cmu_bvh");
  CHECK(other->convention == convention);
  CHECK(other->frames == original->frames);
  CHECK(other->height_m == doctest::Approx(original->height_m));
  // Same joints in every canonical role: the same features, so distance 0.
  QueryInput q;
  q.id = rep->inserted[1];
  QueryParams exact;
  exact.mode = "exact";
  auto r = db->knn(q, 1, exact);
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  REQUIRE(r->hits.size() == 1);
  CHECK(r->hits[0].id == rep->inserted[0]);
  CHECK(r->hits[0].distance <= 1e-9);
  auto exported = db->export_bvh(rep->inserted[1]);
  REQUIRE(exported.ok());
  CHECK(exported->find(exported_line) != std::string::npos);
}

}  // namespace

TEST_CASE("a clip renamed to 3ds Max Biped joint names (with spaces) imports as the same motion") {
  // bvh11 names -> Biped names; every other joint keeps its name.
  const Rename renames[] = {
      {"Hips", "Bip01 Pelvis"},        {"lowerback", "Bip01 Spine"},     {"Chest", "Bip01 Spine1"},
      {"Chest2", "Bip01 Spine2"},      {"Neck", "Bip01 Neck"},           {"Head", "Bip01 Head"},
      {"LeftCollar", "Bip01 L Clavicle"}, {"LeftShoulder", "Bip01 L UpperArm"}, {"LeftElbow", "Bip01 L Forearm"},
      {"LeftWrist", "Bip01 L Hand"},   {"RightCollar", "Bip01 R Clavicle"}, {"RightShoulder", "Bip01 R UpperArm"},
      {"RightElbow", "Bip01 R Forearm"}, {"RightWrist", "Bip01 R Hand"}, {"LeftHip", "Bip01 L Thigh"},
      {"LeftKnee", "Bip01 L Calf"},    {"LeftAnkle", "Bip01 L Foot"},    {"RightHip", "Bip01 R Thigh"},
      {"RightKnee", "Bip01 R Calf"},   {"RightAnkle", "Bip01 R Foot"}};
  check_renamed_clip_is_the_same_motion(renames, "", "biped", "JOINT Bip01 L Thigh\n");
}

// Rigify-like limb names; with "Actor_01:" before every joint no built-in
// table matches, and the structural fallback picks the joints cmu_bvh picks.
constexpr Rename kBlenderRenames[] = {
    {"LeftCollar", "shoulder.L"}, {"LeftShoulder", "upper_arm.L"}, {"LeftElbow", "forearm.L"},
    {"LeftWrist", "hand.L"},      {"RightCollar", "shoulder.R"},   {"RightShoulder", "upper_arm.R"},
    {"RightElbow", "forearm.R"},  {"RightWrist", "hand.R"},        {"LeftHip", "thigh.L"},
    {"LeftKnee", "shin.L"},       {"LeftAnkle", "foot.L"},         {"RightHip", "thigh.R"},
    {"RightKnee", "shin.R"},      {"RightAnkle", "foot.R"}};

TEST_CASE("a clip under names no table knows (Blender-style limbs, a namespace) is mapped by its hierarchy") {
  check_renamed_clip_is_the_same_motion(kBlenderRenames, "Actor_01:", "generic", "JOINT Actor_01:thigh.L\n");
}

TEST_CASE("check_clip_file / mocapdb map: a file's mapping without a database; map --json's joints are a mapping file") {
  TempDir dir;
  const auto renamed = write_renamed_clip(dir.path(), kBlenderRenames, "Actor_01:");
  auto check = check_clip_file(renamed);
  REQUIRE_MESSAGE(check.ok(), check.status().ToString());
  CHECK(check->info.convention == "generic");
  CHECK(check->info.frames == 994);
  CHECK(check->info.height_m > 1.4);
  REQUIRE(check->mapped_joints.size() == kCanonicalJoints);
  CHECK(check->mapped_joints[0] == "Actor_01:Hips");
  CHECK(check->mapped_joints[4] == "Actor_01:upper_arm.L");  // left_shoulder
  auto plain = check_clip_file(fixture("cmu/bvh/131_01.bvh"));
  REQUIRE(plain.ok());
  CHECK(plain->info.convention == "cmu_bvh");
  for (std::size_t i = 0; i < kCanonicalJoints; ++i)  // the same joints under other names
    CHECK(plain->info.joint_map[i] == check->info.joint_map[i]);
  // The CLI: JSON per file; its mapped_joints, saved, maps the file as "user".
  REQUIRE_MESSAGE(std::filesystem::exists(dbtest::cli_binary()), "CLI not built");
  std::string out;
  REQUIRE(dbtest::run_cli(dir.path(), {"map", renamed.string(), "--json"}, out) == 0);
  auto j = nlohmann::json::parse(out, nullptr, false);
  REQUIRE_FALSE(j.is_discarded());
  CHECK(j["convention"] == "generic");
  CHECK(j["frames"] == 994);
  const auto mapping = dir / "from_map.json";
  std::ofstream(mapping) << j["mapped_joints"].dump();
  ImportOptions with_file;
  with_file.mapping_file = mapping;
  auto user = check_clip_file(renamed, with_file);
  REQUIRE_MESSAGE(user.ok(), user.status().ToString());
  CHECK(user->info.convention == "user");
  CHECK(user->info.joint_map == check->info.joint_map);
  // A file that cannot be imported: exit 1, its error in its JSON line, the good file still listed.
  const auto bad = dir / "bad.bvh";
  std::ofstream(bad) << "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n";
  CHECK(dbtest::run_cli(dir.path(), {"map", bad.string(), renamed.string(), "--json"}, out) == 1);
  CHECK(out.find("bad.bvh:") != std::string::npos);
  CHECK(out.find("\"convention\":\"generic\"") != std::string::npos);
  // Inputs with no clip file are refused, as import refuses them.
  const auto empty_dir = dir / "empty";
  std::filesystem::create_directories(empty_dir);
  CHECK(dbtest::run_cli(dir.path(), {"map", empty_dir.string()}, out) == 1);
  // A mapping file that cannot be read fails the command once, naming it.
  CHECK(dbtest::run_cli(dir.path(), {"map", renamed.string(), renamed.string(), "--mapping", (dir / "none.json").string()},
                        out) == 1);
  auto missing = check_clip_file(renamed, [&] {
    ImportOptions o;
    o.mapping_file = dir / "none.json";
    return o;
  }());
  REQUIRE_FALSE(missing.ok());
  CHECK(missing.status().ToString().find("none.json") != std::string::npos);
}

namespace {

// The BVH's joints (ROOT / JOINT lines) in file order, read independently of
// the engine's reader.
std::vector<std::string> bvh_joint_names(const std::filesystem::path& file) {
  std::ifstream in(file);
  std::vector<std::string> names;
  std::string word, name;
  while (in >> word) {
    if (word == "MOTION") break;
    if (word == "ROOT" || word == "JOINT") {
      in >> name;
      names.push_back(name);
    }
  }
  return names;
}

// The features record of `id`, read through the storage layer.
db::FramesRec stored_features(const std::filesystem::path& file, ClipId id) {
  auto env = storage::Environment::open(file, storage::EnvOptions{});
  REQUIRE(env.ok());
  auto t = db::Tables::open(**env);
  REQUIRE(t.ok());
  auto r = (*env)->begin_read();
  REQUIRE(r.ok());
  auto bytes = r->get(t->features, storage::encode_u64(id));
  REQUIRE(bytes.ok());
  auto f = db::decode_features(*bytes, "features");
  REQUIRE_MESSAGE(f.ok(), f.status().ToString());
  return std::move(f).value();
}

// A mapping file for 131_0x's bvh11 names, but the chest mapped to Chest
// (cmu_bvh picks Chest2).
std::filesystem::path write_chest_mapping(const std::filesystem::path& dir) {
  const auto mapping = dir / "map.json";
  std::ofstream(mapping) << R"({"root":"Hips","chest":"Chest","neck":"Neck","head":"Head",
    "left_shoulder":"LeftShoulder","left_elbow":"LeftElbow","left_wrist":"LeftWrist",
    "right_shoulder":"RightShoulder","right_elbow":"RightElbow","right_wrist":"RightWrist",
    "left_hip":"LeftHip","left_knee":"LeftKnee","left_ankle":"LeftAnkle",
    "right_hip":"RightHip","right_knee":"RightKnee","right_ankle":"RightAnkle"})";
  return mapping;
}

}  // namespace

TEST_CASE("a build at another frame rate re-featurises a clip imported with a mapping file through its stored map") {
  TempDir dir;
  const auto file = dir / "db.mocapdb";
  auto db = open_db(file);
  const auto mapping = write_chest_mapping(dir.path());
  ImportOptions with_map;
  with_map.mapping_file = mapping;
  const auto source = fixture("cmu/bvh/131_01.bvh");
  const std::filesystem::path mapped[] = {source};
  auto a = db->import(mapped, with_map);
  REQUIRE(a.ok());
  REQUIRE(a->inserted.size() == 1);
  const ClipId user_clip = a->inserted[0];
  auto info = db->clip(user_clip);
  REQUIRE(info.ok());
  CHECK(info->convention == "user");
  // The stored map names the mapping file's joints, in canonical order.
  const auto names = bvh_joint_names(source);
  REQUIRE(info->joint_map.size() == 16);
  const auto name_of = [&](int canonical) { return names.at(info->joint_map.at(canonical)); };
  CHECK(name_of(0) == "Hips");
  CHECK(name_of(1) == "Chest");
  CHECK(name_of(6) == "LeftWrist");
  CHECK(name_of(15) == "RightAnkle");
  auto joints = db->mapped_joints(user_clip);
  REQUIRE_MESSAGE(joints.ok(), joints.status().ToString());
  REQUIRE(joints->size() == kCanonicalJoints);
  for (std::size_t i = 0; i < kCanonicalJoints; ++i) CHECK((*joints)[i] == name_of(static_cast<int>(i)));
  CHECK(canonical_joint_name(1) == "chest");
  CHECK(canonical_joint_name(15) == "right_ankle");
  CHECK(canonical_joint_name(16).empty());
  CHECK(db->mapped_joints(user_clip + 100).status().code() == Status::Code::kNotFound);
  const std::filesystem::path plain[] = {fixture("cmu/bvh/131_02.bvh"), fixture("cmu/bvh/131_03.bvh")};
  auto b = db->import(plain, ImportOptions{});
  REQUIRE(b.ok());
  auto plain_info = db->clip(b->inserted[0]);
  REQUIRE(plain_info.ok());
  CHECK(plain_info->convention == "cmu_bvh");
  CHECK(names.at(plain_info->joint_map.at(1)) == "Chest2");  // 131_0x share one skeleton
  BuildOptions o = small_build();
  REQUIRE(db->build(o).ok());  // the import's frame rate: nothing recomputed
  o.fps = 20;
  o.retrain = true;
  auto rebuilt = db->build(o);
  REQUIRE_MESSAGE(rebuilt.ok(), rebuilt.status().ToString());
  auto v = db->verify();
  REQUIRE(v.ok());
  CHECK_MESSAGE(v->ok(), (v->problems.empty() ? "" : v->problems.front()));
  db.reset();
  {  // show --json names the mapped joints, and keeps the joint count
    REQUIRE_MESSAGE(std::filesystem::exists(dbtest::cli_binary()),
                    "CLI not built at " << dbtest::cli_binary().string() << " (build target mocapdb_cli)");
    std::string out;
    REQUIRE(dbtest::run_cli(dir.path(), {"show", file.string(), std::to_string(user_clip), "--json"}, out) == 0);
    auto j = nlohmann::json::parse(out, nullptr, false);
    REQUIRE_FALSE(j.is_discarded());
    CHECK(j["joints"] == names.size());
    CHECK(j["mapped_joints"]["chest"] == "Chest");
    CHECK(j["mapped_joints"]["root"] == "Hips");
    CHECK(j["mapped_joints"].size() == kCanonicalJoints);
    CHECK_FALSE(j.contains("mapped_joints_error"));
  }
  // The recomputed features are those of the mapping file's joints, not the
  // built-in table's.
  auto motion = io::read_bvh_file(source);
  REQUIRE(motion.ok());
  auto user = skeleton::load_mapping_file(mapping);
  REQUIRE(user.ok());
  features::FeatureOptions at20;
  at20.fps = 20;
  const auto expected = [&](const skeleton::UserMapping* with) {
    auto m = skeleton::map_to_canonical(*motion, "131_01", with);
    REQUIRE(m.ok());
    auto f = features::compute_features(*motion, *m, at20);
    REQUIRE(f.ok());
    return f->values;
  };
  const auto got = stored_features(file, user_clip);
  CHECK(got.fps == 20);
  const auto want = expected(&*user);
  const auto builtin = expected(nullptr);
  REQUIRE(got.values.size() == want.size());
  CHECK(got.values == want);
  CHECK(builtin != want);  // the two mappings differ in the features, so the check above can fail
}

TEST_CASE("a query file is mapped through a mapping file as import maps it (QueryInput::mapping_file, query --mapping)") {
  TempDir dir;
  const auto file = dir / "db.mocapdb";
  const auto mapping = write_chest_mapping(dir.path());
  const auto source = fixture("cmu/bvh/131_01.bvh");
  ClipId user_clip = 0;
  {
    auto db = open_db(file);
    ImportOptions with_map;
    with_map.mapping_file = mapping;
    const std::filesystem::path mapped[] = {source};
    auto a = db->import(mapped, with_map);
    REQUIRE(a.ok());
    user_clip = a->inserted.at(0);
    const std::filesystem::path plain[] = {fixture("cmu/bvh/131_02.bvh"), fixture("cmu/bvh/131_03.bvh")};
    REQUIRE(db->import(plain, ImportOptions{}).ok());
    REQUIRE(db->build(small_build()).ok());
    const auto distance_to_user_clip = [&](const QueryInput& q) {
      auto r = db->knn(q, 3, QueryParams{});
      REQUIRE_MESSAGE(r.ok(), r.status().ToString());
      for (const auto& h : r->hits)
        if (h.id == user_clip) return h.distance;
      FAIL("the imported clip is not among the answers");
      return -1.0;
    };
    QueryInput q;
    q.file = source;
    q.mapping_file = mapping;
    // The same file through the same mapping: the stored clip itself.
    CHECK(distance_to_user_clip(q) < 1e-6);
    auto top = db->knn(q, 1, QueryParams{});
    REQUIRE(top.ok());
    CHECK(top->hits.at(0).id == user_clip);
    // Through the built-in table (Chest2 for the chest) it is another clip.
    q.mapping_file.reset();
    CHECK(distance_to_user_clip(q) > 1e-3);
    q.mapping_file = dir / "missing.json";
    auto missing = db->knn(q, 1, QueryParams{});
    REQUIRE_FALSE(missing.ok());
    CHECK(missing.status().ToString().find("missing.json") != std::string::npos);
    // A skeleton neither a built-in table nor the structural fallback maps
    // (ankles without a side): refused without a mapping, answered with one.
    const auto renamed = dir / "renamed.bvh";
    const auto unsided = [](const std::string& from) { return "Ankle" + std::string(from[0] == 'L' ? "A" : "B"); };
    {
      std::ifstream in(source);
      std::stringstream text;
      text << in.rdbuf();
      std::string bvh = text.str();
      for (const std::string from : {"LeftAnkle", "RightAnkle"}) {
        for (std::size_t at = bvh.find(from); at != std::string::npos; at = bvh.find(from, at))
          bvh.replace(at, from.size(), unsided(from));
      }
      std::ofstream(renamed) << bvh;
    }
    const auto renamed_mapping = dir / "renamed.json";
    {
      std::ifstream in(mapping);
      std::stringstream text;
      text << in.rdbuf();
      std::string json_text = text.str();
      for (const std::string from : {"LeftAnkle", "RightAnkle"})
        json_text.replace(json_text.find(from), from.size(), unsided(from));
      std::ofstream(renamed_mapping) << json_text;
    }
    q.file = renamed;
    q.mapping_file.reset();
    auto unmapped = db->knn(q, 1, QueryParams{});
    REQUIRE_FALSE(unmapped.ok());
    CHECK(unmapped.status().IsInvalidArgument());
    CHECK(unmapped.status().ToString().find("give a mapping file") != std::string::npos);
    q.mapping_file = renamed_mapping;
    CHECK(distance_to_user_clip(q) < 1e-6);  // the same motion and joints under other names
  }
  REQUIRE_MESSAGE(std::filesystem::exists(dbtest::cli_binary()),
                  "CLI not built at " << dbtest::cli_binary().string() << " (build target mocapdb_cli)");
  std::string out;
  REQUIRE(dbtest::run_cli(dir.path(), {"query", file.string(), source.string(), "--mapping", mapping.string(), "--k",
                                       "1", "--json"},
                          out) == 0);
  auto j = nlohmann::json::parse(out, nullptr, false);
  REQUIRE_FALSE(j.is_discarded());
  CHECK(j["hits"][0]["id"] == user_clip);
  CHECK(j["hits"][0]["distance"].get<double>() < 1e-6);
  CHECK(dbtest::run_cli(dir.path(), {"query", file.string(), "--id", std::to_string(user_clip), "--mapping",
                                     mapping.string(), "--k", "1"},
                        out) == 2);
  CHECK(dbtest::run_cli(dir.path(), {"query", file.string(), source.string(), "--mapping", "", "--k", "1"}, out) == 2);
  // A mapping file that cannot be read fails the command once, before any query.
  CHECK(dbtest::run_cli(dir.path(), {"query", file.string(), source.string(), source.string(), "--mapping",
                                     (dir / "missing.json").string(), "--k", "1", "--json"},
                        out) == 1);
  CHECK(out.empty());
  // Usage errors the argument parser finds exit 2 as well (not its own codes).
  CHECK(dbtest::run_cli(dir.path(), {"query", file.string(), "--no-such-flag"}, out) == 2);
  CHECK(dbtest::run_cli(dir.path(), {"bench", "query", file.string(), "--k", "3", "--range", "5"}, out) == 2);
  CHECK(dbtest::run_cli(dir.path(), {"query", "--help"}, out) == 0);
  // Numbers out of range are usage errors, not wrapped into huge unsigned values.
  for (const std::vector<std::string>& bad :
       {std::vector<std::string>{"--k", "-1"}, {"--k", "0"}, {"--k", "99999999999999999999"}, {"--k", "2", "--id", "-1"},
        {"--range", "-1"}, {"--range", "nan"}}) {
    std::vector<std::string> args = {"query", file.string(), "--id", std::to_string(user_clip)};
    args.insert(args.end(), bad.begin(), bad.end());
    std::string err;
    CHECK_MESSAGE(dbtest::run_cli(dir.path(), args, out, &err) == 2, bad.front() << " " << bad[1]);
  }
  CHECK(dbtest::run_cli(dir.path(), {"eval", file.string(), "--k", "-1"}, out) == 2);
  dbtest::write_file(dir / "ids.txt", "-3\n");
  CHECK(dbtest::run_cli(dir.path(), {"query", file.string(), "--ids-from", (dir / "ids.txt").string(), "--k", "1"},
                        out) == 2);
  // A non-strict import in which every file fails exits 1 and writes nothing.
  const std::string before = dbtest::read_file(file);
  std::string err;
  CHECK(dbtest::run_cli(dir.path(), {"import", file.string(), testing::fixture("bad/nan_value.bvh").string()}, out,
                        &err) == 1);
  CHECK(err.find("no file imported") != std::string::npos);
  CHECK(dbtest::read_file(file) == before);
  // Only duplicates: exit 0, and nothing written either.
  CHECK(dbtest::run_cli(dir.path(), {"import", file.string(), source.string(), "--json"}, out) == 0);
  auto imported = nlohmann::json::parse(out, nullptr, false);
  REQUIRE_FALSE(imported.is_discarded());
  CHECK(imported["inserted"] == 0);
  CHECK(imported["inserted_ids"].empty());
  CHECK(imported["duplicates"].size() == 1);
  CHECK(dbtest::read_file(file) == before);
}

TEST_CASE("clips stored without a joint map (older builds): a build at another frame rate recomputes the "
          "built-in mapping, and refuses a mapping file's clip, naming it") {
  TempDir dir;
  const auto file = dir / "db.mocapdb";
  const auto mapping = write_chest_mapping(dir.path());
  ClipId user_clip = 0;
  {
    auto db = open_db(file);
    ImportOptions with_map;
    with_map.mapping_file = mapping;
    const std::filesystem::path mapped[] = {fixture("cmu/bvh/131_01.bvh")};
    auto a = db->import(mapped, with_map);
    REQUIRE(a.ok());
    user_clip = a->inserted[0];
    const std::filesystem::path plain[] = {fixture("cmu/bvh/131_02.bvh"), fixture("cmu/bvh/131_03.bvh")};
    REQUIRE(db->import(plain, ImportOptions{}).ok());
    REQUIRE(db->build(small_build()).ok());
  }
  {  // Every clip record rewritten as an older build wrote it: no joint map.
    auto env = storage::Environment::open(file, storage::EnvOptions{});
    REQUIRE(env.ok());
    auto t = db::Tables::open(**env);
    REQUIRE(t.ok());
    Status s = (*env)->write([&](storage::WriteTxn& w) -> Status {
      std::vector<std::pair<std::string, std::string>> rewritten;
      auto c = w.cursor(t->clips);
      for (bool ok = c.first(); ok; ok = c.next()) {
        auto info = db::decode_clip(c.value(), "clips");
        if (!info.ok()) return info.status();
        if (info->joint_map.size() != 16) return Status::FailedPrecondition("a new clip record without its joint map");
        info->joint_map.clear();
        rewritten.emplace_back(std::string(c.key()), db::encode_clip(*info, 0));
      }
      for (const auto& [k, v] : rewritten) MOCAPDB_RETURN_IF_ERROR(w.put(t->clips, k, v));
      return c.status();
    });
    REQUIRE_MESSAGE(s.ok(), s.ToString());
  }
  auto db = open_db(file);
  CHECK(db->clip(user_clip)->joint_map.empty());
  auto joints = db->mapped_joints(user_clip);
  REQUIRE(joints.ok());
  CHECK(joints->empty());
  auto v = db->verify();
  REQUIRE(v.ok());
  CHECK(v->ok());
  BuildOptions o = small_build();
  o.fps = 20;
  o.retrain = true;
  auto refused = db->build(o);
  REQUIRE_FALSE(refused.ok());
  CHECK(refused.status().code() == Status::Code::kFailedPrecondition);
  CHECK_MESSAGE(refused.status().ToString().find("mapping file") != std::string::npos, refused.status().ToString());
  CHECK(refused.status().ToString().find("131_01") != std::string::npos);
  REQUIRE(db->remove(user_clip).ok());
  auto rebuilt = db->build(o);  // the built-in table maps the others again
  REQUIRE_MESSAGE(rebuilt.ok(), rebuilt.status().ToString());
}

TEST_CASE("build's idle trimming reaches the stored model and the embeddings, and 0 turns it off") {
  TempDir dir;
  auto db = open_db(dir / "db.mocapdb");
  REQUIRE(db->import(cmu_files(), ImportOptions{}).ok());
  const auto model_json = [&] { return last_model_json(*db); };
  const auto embedded_frames = [&] {
    std::map<ClipId, std::uint32_t> out;
    auto clips = db->clips();
    REQUIRE(clips.ok());
    for (const auto& c : *clips) out[c.id] = c.embedded_frames;
    return out;
  };
  BuildOptions off = small_build();
  off.idle_trim = 0;
  REQUIRE(db->build(off).ok());
  CHECK(model_json()["idle_trim"]["threshold"].get<double>() == 0.0);
  const auto all_frames = embedded_frames();
  BuildOptions on = small_build();
  on.retrain = true;
  on.idle_trim = 0.5f;
  REQUIRE(db->build(on).ok());
  CHECK(model_json()["idle_trim"]["threshold"].get<double>() == doctest::Approx(0.5));
  CHECK(model_json()["speed_normalize"].get<bool>());  // the default
  CHECK(model_json()["yaw_smoothing_seconds"].get<double>() == 1.0);  // the default
  CHECK(model_json()["dims"].get<int>() == small_build().dims);
  const auto trimmed = embedded_frames();
  REQUIRE(trimmed.size() == all_frames.size());
  std::size_t shorter = 0;
  for (const auto& [id, n] : trimmed) {
    CHECK(n <= all_frames.at(id));
    CHECK(n >= std::min<std::uint32_t>(8, all_frames.at(id)));
    shorter += n < all_frames.at(id);
  }
  CHECK(shorter > 0);  // the start-walk-stop takes stand still at both ends
  auto v = db->verify();
  REQUIRE(v.ok());
  CHECK(v->ok());
}

TEST_CASE("a speed-normalised model marks the file format 4, DTW's ERP term 5, yaw smoothing 6 (older builds refuse them); without any the file stays 3") {
  TempDir dir;
  auto db = open_db(dir / "db.mocapdb");
  REQUIRE(db->import(cmu_files(), ImportOptions{}).ok());
  const auto format = [&] { return meta_format(*db); };
  const auto params = [&] {
    nlohmann::json out;
    REQUIRE(db->dump(DumpOptions{"meta", false}, [&](std::string_view line) {
                 auto j = nlohmann::json::parse(line);
                 if (j["key"] == "params") out = j["value"];
                 return Status::OK();
               }).ok());
    return out;
  };
  BuildOptions off = small_build();
  off.speed_normalize = false;
  off.erp_weight = 0;
  off.yaw_smoothing = 0;
  REQUIRE(db->build(off).ok());
  CHECK(format() == R"({"version":3})");
  CHECK(last_model_json(*db)["yaw_smoothing_seconds"].get<double>() == 0.0);
  CHECK_FALSE(last_model_json(*db)["speed_normalize"].get<bool>());
  CHECK(params()["erp_weight"].get<double>() == 0.0);
  CHECK(params()["erp_scale"].get<double>() == 0.0);
  BuildOptions on = small_build();
  on.retrain = true;
  on.erp_weight = 0;
  on.yaw_smoothing = 0;
  REQUIRE(db->build(on).ok());
  CHECK(format() == R"({"version":4})");
  CHECK(last_model_json(*db)["speed_normalize"].get<bool>());
  // The defaults add the ERP term: its scale is measured with the new index
  // (the model is kept, so its yaw smoothing stays off).
  BuildOptions defaults = small_build();
  auto built = db->build(defaults);
  REQUIRE(built.ok());
  CHECK(built->index_version == 3);  // another distance: the index is rebuilt though the model is kept
  CHECK(built->erp_scale > 0);
  CHECK(format() == R"({"version":5})");
  CHECK(params()["erp_weight"].get<double>() == defaults.erp_weight);
  CHECK(params()["erp_scale"].get<double>() == built->erp_scale);
  // A build that keeps the index keeps its scale, bit for bit.
  auto again = db->build(defaults);
  REQUIRE(again.ok());
  CHECK(again->index_version == 0);  // no new index: v3 kept
  CHECK(params()["erp_scale"].get<double>() == built->erp_scale);
  CHECK(last_model_json(*db)["yaw_smoothing_seconds"].get<double>() == 0.0);
  // A retrained model takes the default yaw smoothing: 6.
  defaults.retrain = true;
  REQUIRE(db->build(defaults).ok());
  CHECK(format() == R"({"version":6})");
  CHECK(last_model_json(*db)["yaw_smoothing_seconds"].get<double>() == defaults.yaw_smoothing);
  // A later model without any keeps 6 (the file may hold every version).
  off.retrain = true;
  REQUIRE(db->build(off).ok());
  CHECK(format() == R"({"version":6})");
  CHECK(params()["erp_scale"].get<double>() == 0.0);
  db.reset();
  auto reopened = open_db(dir / "db.mocapdb", true);
  auto v = reopened->verify();
  REQUIRE(v.ok());
  CHECK(v->ok());
  CHECK(v->format == 6);
}

TEST_CASE("copy_compacted gives back removed clips' space in a complete copy; the source is untouched") {
  TempDir dir;
  const auto source = dir / "db.mocapdb", copy = dir / "copy.mocapdb";
  auto db = open_db(source);
  REQUIRE(db->import(cmu_files(), {}).ok());
  REQUIRE(db->build(small_build()).ok());
  auto clips = db->clips();
  REQUIRE(clips.ok());
  REQUIRE(clips->size() == 9);
  for (std::size_t i = 0; i < 4; ++i) REQUIRE(db->remove((*clips)[i].id).ok());
  const auto source_bytes = std::filesystem::file_size(source);

  REQUIRE(db->copy_compacted(copy).ok());
  CHECK(std::filesystem::file_size(copy) < source_bytes);
  CHECK(std::filesystem::file_size(source) == source_bytes);
  // A second copy to the same file is refused and leaves it as it was.
  const auto copy_bytes = std::filesystem::file_size(copy);
  CHECK(db->copy_compacted(copy).code() == Status::Code::kAlreadyExists);
  CHECK(std::filesystem::file_size(copy) == copy_bytes);

  auto c = open_db(copy, /*read_only=*/true);
  auto v = c->verify();
  REQUIRE(v.ok());
  CHECK_MESSAGE(v->ok(), (v->problems.empty() ? "" : v->problems.front()));
  auto left = c->clips();
  REQUIRE(left.ok());
  REQUIRE(left->size() == 5);
  QueryInput q;
  q.id = left->front().id;
  for (const char* mode : {"exact", "dri"}) {  // dri: the copy's index is there and used
    QueryParams p;
    p.mode = mode;
    auto a = db->knn(q, 3, p), b = c->knn(q, 3, p);
    REQUIRE_MESSAGE(a.ok(), a.status().ToString());
    REQUIRE_MESSAGE(b.ok(), b.status().ToString());
    CHECK(b->stats.path == a->stats.path);
    REQUIRE(a->hits.size() == b->hits.size());
    for (std::size_t i = 0; i < a->hits.size(); ++i) {
      CHECK(a->hits[i].id == b->hits[i].id);
      CHECK(a->hits[i].distance == b->hits[i].distance);
    }
  }
}

TEST_CASE("hub reduction: the index's default weight, explicit weights, what is refused, and a build without radii") {
  TempDir dir;
  auto db = open_db(dir / "db.mocapdb");
  ImportOptions io;
  io.tags.fixed["source"] = "cmu";  // one class, for eval
  auto files = cmu_files();
  const std::filesystem::path held_back = files.back();
  files.pop_back();
  REQUIRE(db->import(files, io).ok());
  BuildOptions with_hubs = small_build();
  with_hubs.hub_neighbors = 10;  // off by default
  auto built = db->build(with_hubs);
  REQUIRE_MESSAGE(built.ok(), built.status().ToString());
  CHECK(built->seconds_hubs > 0);
  CHECK(built->seconds_hubs <= built->seconds_index);
  // Each clip's stored radius: the mean distance to its 10 nearest other
  // clips — here all 7 others (the index's k-NN visits every clip when k
  // exceeds them), checked against the exact scan's plain distances.
  std::map<ClipId, double> stored_radius;
  DumpOptions refdist;
  refdist.table = "refdist";
  REQUIRE(db->dump(refdist, [&](std::string_view line) {
              const auto j = nlohmann::json::parse(line);
              stored_radius[j.at("key").get<ClipId>()] = j.at("value").at("hub_radius").get<double>();
            }).ok());
  REQUIRE(stored_radius.size() == files.size());
  QueryParams exact_plain;
  exact_plain.mode = "exact";
  exact_plain.hub_weight = 0;
  for (const auto& [id, radius] : stored_radius) {
    QueryInput by_id;
    by_id.id = id;
    auto all = db->knn(by_id, 10, exact_plain);
    REQUIRE(all.ok());
    REQUIRE(all->hits.size() == files.size() - 1);
    double sum = 0;
    for (const Hit& h : all->hits) sum += h.distance;
    CHECK(radius == doctest::Approx(sum / static_cast<double>(all->hits.size())).epsilon(1e-6));
  }
  auto check_scores = [](const QueryResult& r, double w) {
    CHECK(r.stats.hub_weight == doctest::Approx(w));
    for (std::size_t i = 0; i < r.hits.size(); ++i) {
      CHECK(r.hits[i].score <= r.hits[i].distance);
      CHECK(r.hits[i].score >= (1 - w) * r.hits[i].distance - 1e-12);
      if (i > 0) CHECK(r.hits[i - 1].score <= r.hits[i].score);
    }
  };
  auto same_answers = [](const QueryResult& a, const QueryResult& b) {
    REQUIRE(a.hits.size() == b.hits.size());
    for (std::size_t i = 0; i < a.hits.size(); ++i) {
      CHECK(a.hits[i].id == b.hits[i].id);
      CHECK(a.hits[i].score == doctest::Approx(b.hits[i].score).epsilon(1e-9));
    }
  };
  // A file query (new clip) and the held-back file inserted later (its radius is the fill).
  QueryInput q;
  q.file = fixture("cmu/bvh/131_02.bvh");
  QueryParams exact, by_default, plain, strong;
  exact.mode = "exact";
  plain.hub_weight = 0;
  strong.hub_weight = 0.9;
  for (int round = 0; round < 2; ++round) {
    CAPTURE(round);
    auto d = db->knn(q, 5, by_default);
    REQUIRE_MESSAGE(d.ok(), d.status().ToString());
    CHECK(d->stats.path == "dri");
    check_scores(*d, BuildOptions{}.hub_weight);
    auto e = db->knn(q, 5, exact);
    REQUIRE(e.ok());
    same_answers(*d, *e);
    // The clip's own file is its duplicate: still first at any weight.
    CHECK(d->hits[0].name == "131_02");
    auto s = db->knn(q, 5, strong);
    REQUIRE(s.ok());
    check_scores(*s, 0.9);
    CHECK(s->hits[0].name == "131_02");
    auto p = db->knn(q, 5, plain);
    REQUIRE(p.ok());
    check_scores(*p, 0);
    for (const Hit& h : p->hits) CHECK(h.score == h.distance);
    if (round == 0) {
      std::vector<std::filesystem::path> one{held_back};
      auto re = db->import(one, io);
      REQUIRE(re.ok());
      CHECK(re->indexed == 1);
    }
  }
  auto st = db->stats();
  REQUIRE(st.ok());
  CHECK(st->hub_neighbors == with_hubs.hub_neighbors);
  CHECK(st->hub_weight == doctest::Approx(BuildOptions{}.hub_weight));
  CHECK(st->clips_without_hub_radius == 1);  // the held-back file, inserted after the build
  // What is refused, by name.
  QueryParams bad = by_default;
  for (double w : {1.0, 1.5, std::numeric_limits<double>::quiet_NaN()}) {
    bad.hub_weight = w;
    CHECK(db->knn(q, 3, bad).status().IsInvalidArgument());
  }
  bad.hub_weight = 0.5;
  auto ranged = db->range(q, 1.0, bad);
  CHECK(ranged.status().IsInvalidArgument());
  CHECK(ranged.status().ToString().find("k-NN") != std::string::npos);
  QueryParams erp;
  erp.distance = "erp";  // not the index's distance: its radii do not apply
  auto plain_erp = db->knn(q, 3, erp);
  REQUIRE(plain_erp.ok());
  CHECK(plain_erp->stats.hub_weight == 0);
  erp.hub_weight = 0.3;
  CHECK(db->knn(q, 3, erp).status().code() == Status::Code::kFailedPrecondition);
  // eval with an explicit weight and a range: its k-NN queries use the
  // weight, its range queries plain distance (a weight there is refused).
  EvalOptions eo;
  eo.tag = "source";
  eo.k = 3;
  eo.range = 1e9;  // every clip
  eo.params.hub_weight = 0.5;
  auto ev = db->evaluate(eo);
  REQUIRE_MESSAGE(ev.ok(), ev.status().ToString());
  CHECK(ev->hub_weight == doctest::Approx(0.5));
  CHECK(ev->overall.range_recall == doctest::Approx(1.0));
  CHECK(ev->overall.range_precision == doctest::Approx(1.0));
  BuildOptions bad_build = small_build();
  bad_build.index_only = true;
  bad_build.hub_weight = 1;
  CHECK(db->build(bad_build).status().IsInvalidArgument());
  // An index built without radii: no hub reduction by default, refused when asked.
  BuildOptions no_hubs = small_build();
  no_hubs.index_only = true;
  no_hubs.hub_neighbors = 0;
  auto rebuilt = db->build(no_hubs);
  REQUIRE(rebuilt.ok());
  CHECK(rebuilt->seconds_hubs == 0);
  auto unreduced = db->knn(q, 3, by_default);
  REQUIRE(unreduced.ok());
  check_scores(*unreduced, 0);
  auto st0 = db->stats();
  REQUIRE(st0.ok());
  CHECK(st0->hub_neighbors == 0);
  CHECK(st0->hub_weight == 0);
  CHECK(st0->clips_without_hub_radius == 0);
  CHECK(db->knn(q, 3, strong).status().code() == Status::Code::kFailedPrecondition);
  auto v = db->verify();
  REQUIRE(v.ok());
  CHECK_MESSAGE(v->ok(), (v->problems.empty() ? "" : v->problems.front()));
}

TEST_CASE("a tag filter's mask follows the snapshot: a removed clip never passes, a re-tagged one moves") {
  TempDir dir;
  auto db = open_db(dir / "db.mocapdb");
  REQUIRE(db->import(cmu_files(), {}).ok());
  REQUIRE(db->build(small_build()).ok());
  auto clips = db->clips();
  REQUIRE(clips.ok());
  REQUIRE(clips->size() == 9);
  REQUIRE(db->write([&](WriteBatch& batch) {
               for (const ClipInfo& c : *clips) MOCAPDB_RETURN_IF_ERROR(batch.set_tag(c.id, "kind", "a"));
               return Status::OK();
             })
              .ok());
  QueryInput q;
  q.id = clips->front().id;
  const auto filtered = [&](const char* mode, const char* value) {
    QueryParams p;
    p.mode = mode;
    p.slack = 0.9;  // loose bounds: the index paths answer exactly on 9 clips
    p.tag_filter = {{"kind", value}};
    auto r = db->knn(q, 20, p);
    REQUIRE_MESSAGE(r.ok(), r.status().ToString());
    std::set<ClipId> ids;
    for (const Hit& h : r->hits) ids.insert(h.id);
    return ids;
  };
  for (const char* mode : {"exact", "dri", "auto"}) CHECK(filtered(mode, "a").size() == 8);  // all but the query
  // Remove one clip and re-tag another: the next snapshot's mask (postings
  // rebuilt for it) sees both.
  const ClipId removed = (*clips)[3].id, moved = (*clips)[5].id;
  REQUIRE(db->remove(removed).ok());
  REQUIRE(db->write([&](WriteBatch& batch) { return batch.set_tag(moved, "kind", "b"); }).ok());
  for (const char* mode : {"exact", "dri", "auto"}) {
    CAPTURE(mode);
    const auto a = filtered(mode, "a"), b = filtered(mode, "b");
    CHECK(a.size() == 6);
    CHECK(a.count(removed) == 0);
    CHECK(a.count(moved) == 0);
    CHECK(b == std::set<ClipId>{moved});
  }
}

TEST_CASE("tag_exclude keeps tagged clips out of every path; eval --across ranks each query against other conditions") {
  TempDir dir;
  auto db = open_db(dir / "db.mocapdb");
  auto files = cmu_files();
  auto report = db->import(files, {});
  REQUIRE_MESSAGE(report.ok(), report.status().ToString());
  auto clips = db->clips();
  REQUIRE(clips.ok());
  REQUIRE(clips->size() == 9);
  // content: BVH (subject 131) vs AMC; style: alternating, one clip without it.
  std::map<ClipId, std::string> content, style;
  REQUIRE(db->write([&](WriteBatch& batch) {
               for (std::size_t i = 0; i < clips->size(); ++i) {
                 const ClipInfo& c = (*clips)[i];
                 content[c.id] = c.format == "bvh" ? "walkish" : "dance";
                 MOCAPDB_RETURN_IF_ERROR(batch.set_tag(c.id, "content", content[c.id]));
                 MOCAPDB_RETURN_IF_ERROR(batch.set_tag(c.id, "take", std::to_string(c.id)));  // one clip per value
                 if (i == 4) continue;
                 style[c.id] = i % 2 ? "odd" : "even";
                 MOCAPDB_RETURN_IF_ERROR(batch.set_tag(c.id, "style", style[c.id]));
               }
               return Status::OK();
             })
              .ok());
  REQUIRE(db->build(small_build()).ok());

  QueryParams exact;
  exact.mode = "exact";
  exact.hub_weight = 0;
  // Brute force: the exact ranking of every other clip, without one style.
  auto ranking_without = [&](ClipId id, const std::string& dropped) {
    QueryInput q;
    q.id = id;
    auto all = db->knn(q, 8, exact);
    REQUIRE(all.ok());
    std::vector<ClipId> ranking;
    for (const Hit& h : all->hits)
      if (!(style.count(h.id) && style[h.id] == dropped)) ranking.push_back(h.id);
    return ranking;
  };
  for (const ClipInfo& query : *clips) {
    QueryInput q;
    q.id = query.id;
    const std::vector<ClipId> want = ranking_without(query.id, "odd");
    for (const char* mode : {"exact", "naive", "one_way", "dri"}) {
      CAPTURE(mode);
      QueryParams p = exact;
      p.mode = mode;
      p.slack = 0.9;  // loose bounds: the index paths find the exact answers on 9 clips
      p.tag_exclude = {{"style", "odd"}};
      auto r = db->knn(q, 8, p);
      REQUIRE_MESSAGE(r.ok(), r.status().ToString());
      std::vector<ClipId> got;
      for (const Hit& h : r->hits) got.push_back(h.id);
      CHECK(got == want);
      // Two exclusions of one key: both values gone, the untagged clip stays.
      p.tag_exclude.emplace_back("style", "even");
      auto none = db->knn(q, 8, p);
      REQUIRE(none.ok());
      for (const Hit& h : none->hits) CHECK(style.count(h.id) == 0);
      CHECK(none->hits.size() == (style.count(query.id) ? 1u : 0u));
    }
  }

  // eval --across style against the same brute force: each query that has a
  // style, ranked among the clips of the other style and the untagged one.
  EvalOptions eo;
  eo.tag = "content";
  eo.across = "style";
  eo.k = 2;
  eo.params = exact;
  auto ev = db->evaluate(eo);
  REQUIRE_MESSAGE(ev.ok(), ev.status().ToString());
  std::size_t queries = 0;
  double p1 = 0, ap_sum = 0;
  for (const ClipInfo& query : *clips) {
    if (!style.count(query.id)) continue;
    const std::vector<ClipId> ranking = ranking_without(query.id, style[query.id]);
    std::size_t relevant = 0;
    for (ClipId id : ranking) relevant += content[id] == content[query.id];
    if (relevant == 0) continue;
    ++queries;
    p1 += content[ranking.front()] == content[query.id];
    double ap = 0;
    std::size_t seen_relevant = 0;
    for (std::size_t i = 0; i < ranking.size(); ++i)
      if (content[ranking[i]] == content[query.id]) ap += static_cast<double>(++seen_relevant) / static_cast<double>(i + 1);
    ap_sum += ap / static_cast<double>(relevant);
  }
  REQUIRE(queries > 0);
  CHECK(ev->overall.queries == queries);
  CHECK(ev->overall.precision_at_1 == doctest::Approx(p1 / static_cast<double>(queries)));
  CHECK(ev->overall.mean_average_precision == doctest::Approx(ap_sum / static_cast<double>(queries)));
  CHECK(ev->recall_vs_exact == doctest::Approx(1.0));
  // The index path under the same exclusion (loose bounds: exact on 9 clips).
  EvalOptions on_index = eo;
  on_index.params.mode = "dri";
  on_index.params.slack = 0.9;
  auto evi = db->evaluate(on_index);
  REQUIRE_MESSAGE(evi.ok(), evi.status().ToString());
  CHECK(evi->path == "dri");
  CHECK(evi->overall.queries == queries);
  CHECK(evi->overall.precision_at_1 == doctest::Approx(p1 / static_cast<double>(queries)));
  CHECK(evi->recall_vs_exact == doctest::Approx(1.0));
  // Refused: a class key as the condition, and filters eval cannot follow.
  EvalOptions bad = eo;
  bad.across = "content";
  CHECK(db->evaluate(bad).status().IsInvalidArgument());
  bad = eo;
  bad.params.tag_exclude = {{"style", "odd"}};
  CHECK(db->evaluate(bad).status().IsInvalidArgument());
  bad = eo;
  bad.tag = "take";  // every class a single clip: nothing to find
  bad.across.clear();
  CHECK(db->evaluate(bad).status().code() == Status::Code::kFailedPrecondition);
  bad.sample = 3;
  CHECK(db->evaluate(bad).status().code() == Status::Code::kFailedPrecondition);
  // Without --across every clip is a query and sees every other clip.
  eo.across.clear();
  auto plain = db->evaluate(eo);
  REQUIRE(plain.ok());
  CHECK(plain->overall.queries == 9);
  REQUIRE_FALSE(plain->misses.empty());  // three, on these clips: the checks below run
  CHECK(static_cast<double>(plain->misses.size()) == doctest::Approx(9 * (1 - plain->overall.precision_at_1)));
  for (const EvalMiss& m : plain->misses) {
    REQUIRE(m.query.id.has_value());
    CHECK(m.query_class == content.at(*m.query.id));
    CHECK(m.answer_class == content.at(m.answer));
    CHECK(m.answer_class != m.query_class);
  }
  eo.across = "no-such-tag";
  CHECK(db->evaluate(eo).status().code() == Status::Code::kFailedPrecondition);
}

TEST_CASE("eval --queries: held-out files, labelled as import labels them, scored against a brute-force ranking") {
  TempDir dir;
  auto db = open_db(dir / "db.mocapdb");
  std::vector<std::filesystem::path> stored, held_out;
  for (const auto& f : cmu_files()) {
    const std::string stem = f.stem().string();
    (stem == "131_01" || stem == "lambada" ? held_out : stored).push_back(f);
  }
  REQUIRE(stored.size() == 7);
  REQUIRE(held_out.size() == 2);
  REQUIRE(db->import(stored, {}).ok());
  auto clips = db->clips();
  REQUIRE(clips.ok());
  std::map<ClipId, std::string> content, style;
  REQUIRE(db->write([&](WriteBatch& batch) {
               for (std::size_t i = 0; i < clips->size(); ++i) {
                 const ClipInfo& c = (*clips)[i];
                 content[c.id] = c.format == "bvh" ? "walkish" : "dance";
                 style[c.id] = i % 2 ? "odd" : "even";
                 MOCAPDB_RETURN_IF_ERROR(batch.set_tag(c.id, "content", content[c.id]));
                 MOCAPDB_RETURN_IF_ERROR(batch.set_tag(c.id, "style", style[c.id]));
               }
               return Status::OK();
             })
              .ok());
  REQUIRE(db->build(small_build()).ok());
  // Query files: the two held out, a copy labelled with a class no stored
  // clip has, a copy without a row, and a file that does not parse.
  const auto juggle = dir / "juggle_1.bvh", unlabelled = dir / "nolabel.bvh", broken = dir / "broken.bvh";
  const auto& held_out_bvh = held_out[0].extension() == ".bvh" ? held_out[0] : held_out[1];
  std::filesystem::copy_file(held_out_bvh, juggle);
  std::filesystem::copy_file(held_out_bvh, unlabelled);
  std::ofstream(broken) << "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n";
  const auto manifest = dir / "labels.csv";
  // 131_01's style is one no stored clip has: with across its whole class is relevant.
  std::ofstream(manifest) << "file,content,style\n131_01,walkish,purple\nlambada,dance,even\njuggle_1,juggle,odd\n";
  EvalOptions eo;
  eo.tag = "content";
  eo.k = 2;
  eo.params.mode = "exact";
  eo.params.hub_weight = 0;
  eo.query_files = {held_out[0], held_out[1], juggle, unlabelled, broken};
  eo.query_import.tags.manifest = manifest;
  const std::map<std::string, std::pair<std::string, std::string>> label = {
      {"131_01", {"walkish", "purple"}}, {"lambada", {"dance", "even"}}};
  // Brute force: every stored clip by exact distance (the naive scan), then
  // P@1, AP and R-precision over the clips the query may see.
  double rp_sum = 0;
  const auto expected = [&](bool across) {
    double p1 = 0, ap_sum = 0;
    rp_sum = 0;
    std::size_t n = 0;
    for (const auto& f : held_out) {
      const auto& [cls, condition] = label.at(f.stem().string());
      QueryInput q;
      q.file = f;
      QueryParams naive;
      naive.mode = "naive";
      naive.hub_weight = 0;
      auto all = db->knn(q, 100, naive);
      REQUIRE_MESSAGE(all.ok(), all.status().ToString());
      REQUIRE(all->hits.size() == 7);
      std::vector<ClipId> ranking;
      for (const Hit& h : all->hits)
        if (!across || style.at(h.id) != condition) ranking.push_back(h.id);
      std::size_t relevant = 0;
      for (ClipId id : ranking) relevant += content.at(id) == cls;
      REQUIRE(relevant > 0);
      ++n;
      p1 += content.at(ranking.front()) == cls;
      double ap = 0;
      std::size_t seen = 0;
      for (std::size_t i = 0; i < ranking.size(); ++i)
        if (content.at(ranking[i]) == cls) ap += static_cast<double>(++seen) / static_cast<double>(i + 1);
      ap_sum += ap / static_cast<double>(relevant);
      std::size_t in_r = 0;
      for (std::size_t i = 0; i < relevant; ++i) in_r += content.at(ranking[i]) == cls;
      rp_sum += static_cast<double>(in_r) / static_cast<double>(relevant);
    }
    rp_sum /= static_cast<double>(n);
    return std::make_tuple(n, p1 / static_cast<double>(n), ap_sum / static_cast<double>(n));
  };
  for (bool across : {false, true}) {
    CAPTURE(across);
    EvalOptions o = eo;
    if (across) o.across = "style";
    auto ev = db->evaluate(o);
    REQUIRE_MESSAGE(ev.ok(), ev.status().ToString());
    const auto [n, p1, map] = expected(across);
    CHECK(ev->overall.queries == n);
    CHECK(ev->overall.precision_at_1 == doctest::Approx(p1));
    CHECK(ev->overall.mean_average_precision == doctest::Approx(map));
    CHECK(ev->overall.r_precision == doctest::Approx(rp_sum));
    REQUIRE(ev->misses.size() == 1);  // one of the two, on these clips: the checks below run
    // The misses: every query whose first answer is of another class, named.
    CHECK(static_cast<double>(ev->misses.size()) == doctest::Approx(static_cast<double>(n) * (1 - p1)));
    for (const EvalMiss& m : ev->misses) {
      REQUIRE_FALSE(m.query.file.empty());
      CHECK(m.query_class == label.at(m.query.file.stem().string()).first);
      CHECK(m.answer_class == content.at(m.answer));
      CHECK(m.answer_class != m.query_class);
      CHECK(std::isfinite(m.distance));
      CHECK_FALSE(m.answer_name.empty());
    }
    CHECK(ev->skipped_queries == 2);  // the juggle copy (no stored clip of its class) and the unlabelled copy
    REQUIRE(ev->failures.size() == 1);
    CHECK(ev->failures[0].file == broken.string());
    CHECK(ev->failures[0].error.find("broken.bvh") != std::string::npos);
    // The index path (loose bounds: exact on 7 clips) scores the same.
    o.params.mode = "dri";
    o.params.slack = 0.9;
    auto evi = db->evaluate(o);
    REQUIRE_MESSAGE(evi.ok(), evi.status().ToString());
    CHECK(evi->path == "dri");
    CHECK(evi->overall.precision_at_1 == doctest::Approx(p1));
    CHECK(evi->recall_vs_exact == doctest::Approx(1.0));
  }
  // Range queries of the held-out files: a radius past every stored clip
  // returns them all (recall 1, precision = the class's share of the seven).
  {
    EvalOptions o = eo;
    o.range = 1e9;
    auto ev = db->evaluate(o);
    REQUIRE_MESSAGE(ev.ok(), ev.status().ToString());
    std::map<std::string, double> share;
    for (const auto& [id, cls] : content) share[cls] += 1.0 / 7;
    CHECK(ev->overall.range_recall == doctest::Approx(1.0));
    CHECK(ev->overall.range_precision == doctest::Approx((share.at("walkish") + share.at("dance")) / 2));
    o.range = std::numeric_limits<double>::infinity();
    CHECK(db->evaluate(o).status().IsInvalidArgument());
  }
  // A sample: files in a seeded order until that many were scored.
  {
    EvalOptions o = eo;
    o.sample = 1;
    std::set<std::string> drawn;  // the class of the one file scored, over seeds
    for (std::uint64_t seed = 1; seed <= 8; ++seed) {
      o.seed = seed;
      auto a = db->evaluate(o), b = db->evaluate(o);
      REQUIRE(a.ok());
      REQUIRE(b.ok());
      CHECK(a->overall.queries == 1);
      CHECK(a->overall.mean_average_precision == b->overall.mean_average_precision);
      CHECK(a->skipped_queries + a->failures.size() <= 3);
      REQUIRE(a->per_class.size() == 1);
      drawn.insert(a->per_class.begin()->first);
    }
    CHECK(drawn.size() == 2);  // seeds draw different files
  }
  // Every file failing: the first failure is the error.
  {
    EvalOptions o = eo;
    o.query_files = {broken};
    auto all_failed = db->evaluate(o);
    REQUIRE_FALSE(all_failed.ok());
    CHECK(all_failed.status().IsInvalidArgument());
    CHECK(all_failed.status().ToString().find("broken.bvh:5") != std::string::npos);
  }
  // A held-out file is not excluded from its own ranking: a stored copy of it
  // is found first, at distance 0.
  {
    EvalOptions o = eo;
    o.query_files = {stored.front()};
    o.query_import.tags = {};
    o.query_import.tags.fixed = {{"content", stored.front().extension() == ".bvh" ? "walkish" : "dance"}};
    auto ev = db->evaluate(o);
    REQUIRE_MESSAGE(ev.ok(), ev.status().ToString());
    CHECK(ev->overall.queries == 1);
    CHECK(ev->overall.precision_at_1 == 1.0);
  }
  // No file with a usable class: refused, saying how to label them.
  EvalOptions none = eo;
  none.query_import.tags = {};
  auto refused = db->evaluate(none);
  REQUIRE_FALSE(refused.ok());
  CHECK(refused.status().code() == Status::Code::kFailedPrecondition);
  CHECK(refused.status().ToString().find("--tags-from-name") != std::string::npos);
  // The CLI: --queries with a manifest, --json with the counts and the failure.
  REQUIRE_MESSAGE(std::filesystem::exists(dbtest::cli_binary()),
                  "CLI not built at " << dbtest::cli_binary().string() << " (build target mocapdb_cli)");
  std::string out;
  std::vector<std::string> args = {"eval", (dir / "db.mocapdb").string(), "--k", "2", "--exact", "--hub-weight", "0",
                                   "--json", "--misses", "--manifest", manifest.string(), "--queries"};
  for (const auto& f : eo.query_files) args.push_back(f.string());
  REQUIRE(dbtest::run_cli(dir.path(), args, out) == 0);
  auto j = nlohmann::json::parse(out, nullptr, false);
  REQUIRE_FALSE(j.is_discarded());
  const auto [n, p1, map] = expected(false);
  CHECK(j["overall"]["queries"] == n);
  CHECK(j["overall"]["precision_at_1"].get<double>() == doctest::Approx(p1));
  CHECK(j["query_files"] == 5);
  CHECK(j["skipped_queries"] == 2);
  REQUIRE(j["failures"].size() == 1);
  CHECK(j["failures"][0]["file"] == broken.string());
  CHECK(j["misses"].size() == static_cast<std::size_t>(std::lround(static_cast<double>(n) * (1 - p1))));
  // The text output lists the misses; --queries-from reads the same list.
  const auto list = dir / "queries.txt";
  {
    std::ofstream l(list);
    l << "# held out\n";
    for (const auto& f : eo.query_files) l << f.string() << "\n";
  }
  REQUIRE(dbtest::run_cli(dir.path(), {"eval", (dir / "db.mocapdb").string(), "--k", "2", "--exact", "--hub-weight",
                                       "0", "--misses", "--manifest", manifest.string(), "--queries-from",
                                       list.string()},
                          out) == 0);
  CHECK(out.find("held-out queries: 5 files, 2 evaluated, 2 skipped") != std::string::npos);
  CHECK(out.find("1 queries whose first answer is of another class") != std::string::npos);
  // Labelling options without --queries are a usage error.
  CHECK(dbtest::run_cli(dir.path(), {"eval", (dir / "db.mocapdb").string(), "--manifest", manifest.string()}, out) ==
        2);
}

TEST_CASE("build's discriminant part: trained from the tag when 2+ values have 2+ clips, stored, reported, or off") {
  TempDir dir;
  auto db = open_db(dir / "db.mocapdb");
  auto files = cmu_files();
  const auto later = files.front();  // inserted after the build
  files.erase(files.begin());
  REQUIRE(db->import(files, ImportOptions{}).ok());
  const auto model_json = [&] { return last_model_json(*db); };
  // Off by default; on, but no clip has the tag: the model is unsupervised.
  auto plain = db->build(small_build());
  REQUIRE(plain.ok());
  CHECK(plain->discriminant_dims == 0);
  BuildOptions o = small_build();
  o.retrain = true;
  o.discriminant_tag = "content";
  auto untagged = db->build(o);
  REQUIRE(untagged.ok());
  CHECK(untagged->discriminant_dims == 0);
  const int base = small_build().dims;
  CHECK(model_json()["dims"].get<int>() == base);
  CHECK_FALSE(model_json().contains("discriminant"));
  const auto format = [&] { return meta_format(*db); };
  CHECK(format() == R"({"version":6})");  // a new file (3: sealed records), with a speed-normalised model (4), DTW's ERP term (5) and yaw smoothing (6; format.h)

  auto clips = db->clips();
  REQUIRE(clips.ok());
  REQUIRE(db->write([&](WriteBatch& batch) {
               for (const ClipInfo& c : *clips) {
                 MOCAPDB_RETURN_IF_ERROR(batch.set_tag(c.id, "content", c.format == "bvh" ? "walkish" : "dance"));
                 MOCAPDB_RETURN_IF_ERROR(batch.set_tag(c.id, "take", std::to_string(c.id)));  // one clip per value
               }
               return Status::OK();
             })
              .ok());
  auto sup = db->build(o);
  REQUIRE(sup.ok());
  CHECK(sup->discriminant_dims == 1);  // 2 classes
  CHECK(sup->discriminant_classes == 2);
  CHECK(sup->discriminant_clips == clips->size());
  CHECK(sup->discriminant_tag == "content");
  auto m = model_json();
  CHECK(m["dims"].get<int>() == base + 1);
  CHECK(m["base_dims"].get<int>() == base);
  CHECK(m["discriminant"]["tag"] == "content");
  CHECK(m["discriminant"]["classes"].get<int>() == 2);
  // A query by file is embedded with it, and the index answers like the exact scan.
  QueryInput q;
  q.file = later;
  QueryParams exact;
  exact.mode = "exact";
  auto a = db->knn(q, 4, QueryParams{}), b = db->knn(q, 4, exact);
  REQUIRE(a.ok());
  REQUIRE(b.ok());
  REQUIRE(a->hits.size() == b->hits.size());
  for (std::size_t i = 0; i < a->hits.size(); ++i) CHECK(a->hits[i].id == b->hits[i].id);
  auto v = db->verify();
  REQUIRE(v.ok());
  CHECK_MESSAGE(v->ok(), (v->problems.empty() ? std::string() : v->problems.front()));
  // Format 3 to 6 already hold what format 2 marks (format-1 builds refuse
  // them; they would drop the part): the build leaves it (a format-1 file
  // becomes 2, crash_test); this build reopens it, writable and read-only.
  CHECK(format() == R"({"version":6})");
  db.reset();
  {
    auto ro = open_db(dir / "db.mocapdb", true);
    auto again = ro->knn(q, 4, exact);
    REQUIRE(again.ok());
    CHECK(again->hits.size() == b->hits.size());
  }
  db = open_db(dir / "db.mocapdb");

  // A build without --retrain keeps the model and its part; a clip inserted
  // later is embedded with it, indexed, and answers by id like the scan.
  BuildOptions keep = small_build();
  keep.reindex = true;
  auto kept = db->build(keep);
  REQUIRE(kept.ok());
  CHECK(kept->discriminant_dims == 1);
  CHECK(kept->discriminant_tag == "content");
  CHECK(kept->discriminant_clips == 0);  // nothing trained
  CHECK(model_json()["dims"].get<int>() == base + 1);
  Result<ClipId> inserted = Status::Aborted("not inserted");
  REQUIRE(db->write([&](WriteBatch& batch) {
               inserted = batch.insert_file(later, ImportOptions{});
               return inserted.status();
             })
              .ok());
  REQUIRE_MESSAGE(inserted.ok(), inserted.status().ToString());
  auto info = db->clip(*inserted);
  REQUIRE(info.ok());
  CHECK(info->embedded_frames > 0);
  QueryInput by_id;
  by_id.id = *inserted;
  auto ia = db->knn(by_id, 4, QueryParams{}), ib = db->knn(by_id, 4, exact);
  REQUIRE(ia.ok());
  REQUIRE(ib.ok());
  REQUIRE(ia->hits.size() == ib->hits.size());
  for (std::size_t i = 0; i < ia->hits.size(); ++i) CHECK(ia->hits[i].id == ib->hits[i].id);
  v = db->verify();
  REQUIRE(v.ok());
  CHECK_MESSAGE(v->ok(), (v->problems.empty() ? std::string() : v->problems.front()));

  // A tag whose every value has one clip trains nothing; "none" turns it off.
  o.discriminant_tag = "take";
  auto take = db->build(o);
  REQUIRE(take.ok());
  CHECK(take->discriminant_dims == 0);
  o.discriminant_tag = "none";
  auto none = db->build(o);
  REQUIRE(none.ok());
  CHECK(none->discriminant_dims == 0);
  CHECK(model_json()["dims"].get<int>() == base);
  o.discriminant_tag = "content";
  o.discriminant_weight = 0;
  CHECK(db->build(o).status().IsInvalidArgument());
  o.discriminant_weight = 4;
  o.discriminant_dims = -1;
  CHECK(db->build(o).status().IsInvalidArgument());
  o.discriminant_dims = 65;
  CHECK(db->build(o).status().IsInvalidArgument());
  o.discriminant_dims = 8;
  for (double reg : {1e-7, 1e7, -1.0, std::nan("")}) {
    o.discriminant_regularization = reg;
    CHECK(db->build(o).status().IsInvalidArgument());
  }
  o.discriminant_regularization = 0.01;
  o.discriminant_weight = 2e6f;
  CHECK(db->build(o).status().IsInvalidArgument());
}

TEST_CASE("a plain build that embeds a clip otherwise than stored rebuilds the kept index (its distances no longer hold)") {
  TempDir dir;
  const auto file = dir / "db.mocapdb";
  ClipId changed = 0;
  std::uint32_t first_index = 0;
  {
    auto db = open_db(file);
    REQUIRE(db->import(cmu_files(), ImportOptions{}).ok());
    auto built = db->build(small_build());
    REQUIRE(built.ok());
    CHECK_FALSE(built->index_stale);
    first_index = built->index_version;
    REQUIRE(first_index > 0);
    auto again = db->build(small_build());  // same code, same model: the same embeddings, the index kept
    REQUIRE(again.ok());
    CHECK_FALSE(again->index_stale);
    CHECK(again->index_version == 0);
    changed = db->clips()->front().id;
  }
  {  // One stored embedding as other code would have written it.
    auto env = storage::Environment::open(file, storage::EnvOptions{});
    REQUIRE(env.ok());
    auto t = db::Tables::open(**env);
    REQUIRE(t.ok());
    Status s = (*env)->write([&](storage::WriteTxn& w) -> Status {
      const std::string key = storage::encode_u64(changed);
      auto bytes = w.get(t->embeddings, key);
      if (!bytes.ok()) return bytes.status();
      auto rec = db::decode_embedding(*bytes, "embeddings");
      if (!rec.ok()) return rec.status();
      for (auto& v : rec->values) v = v * 1.25f + 0.5f;
      return w.put(t->embeddings, key, db::encode_embedding(*rec));
    });
    REQUIRE_MESSAGE(s.ok(), s.ToString());
  }
  auto db = open_db(file);
  auto rebuilt = db->build(small_build());
  REQUIRE(rebuilt.ok());
  CHECK(rebuilt->index_stale);
  CHECK(rebuilt->index_version == first_index + 1);
  auto v = db->verify();
  REQUIRE(v.ok());
  CHECK(v->ok());
  auto after = db->build(small_build());
  REQUIRE(after.ok());
  CHECK_FALSE(after->index_stale);
  CHECK(after->index_version == 0);
}

TEST_CASE("a tag key given apart from its value is checked whole: 'a=b' is refused, by set_tag and by import") {
  TempDir dir;
  auto db = open_db(dir / "db.mocapdb");
  REQUIRE(db->import(cmu_files(), ImportOptions{}).ok());
  const ClipId id = db->clips()->front().id;
  Status s = db->write([&](WriteBatch& b) { return b.set_tag(id, "a=b", "c"); });
  CHECK(s.IsInvalidArgument());
  CHECK(s.message().find("tag key 'a=b'") != std::string::npos);
  CHECK(db->clip(id)->tags.count("a=b") == 0);
  CHECK(db->clip(id)->tags.count("a") == 0);
  ImportOptions io;
  io.tags.fixed["x=y"] = "z";
  const std::filesystem::path more[] = {fixture("cmu/asf-amc/lambada.amc")};
  CHECK(db->import(more, io).status().IsInvalidArgument());
  auto v = db->verify();
  REQUIRE(v.ok());
  CHECK(v->ok());
}

TEST_CASE("a model trained at another frame rate during an import: the later batches' features are recomputed at its rate") {
  TempDir dir;
  const auto file = dir / "db.mocapdb";
  auto db = open_db(file);
  const std::filesystem::path first[] = {fixture("cmu/bvh/131_01.bvh"), fixture("cmu/bvh/131_02.bvh"),
                                         fixture("cmu/asf-amc/lambada.amc")};
  REQUIRE(db->import(first, ImportOptions{}).ok());
  REQUIRE(db->build(small_build()).ok());  // a model at 10 fps
  ImportOptions io;
  io.batch = 1;
  const std::filesystem::path more[] = {fixture("cmu/bvh/131_03.bvh"), fixture("cmu/asf-amc/zombie.amc")};
  bool retrained = false;
  auto r = db->import(more, io, [&](const ImportProgress& p) {
    if (p.done == 2 && !retrained) {  // the second batch is parsed and embedded under the old model
      BuildOptions b = small_build();
      b.retrain = true;
      b.fps = 20;
      REQUIRE(db->build(b).ok());
      retrained = true;
    }
  });
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  CHECK(retrained);
  REQUIRE(r->inserted.size() == 2);
  auto v = db->verify();
  REQUIRE(v.ok());
  CHECK(v->ok());
  db.reset();
  CHECK(stored_features(file, r->inserted[1]).fps == 20);
}

TEST_CASE("import reads each file once, and never a FIFO named .bvh (it could be read forever)") {
  TempDir dir;
  auto db = open_db(dir / "db.mocapdb");
  const auto pipe = dir / "pipe.bvh";
  REQUIRE(::mkfifo(pipe.c_str(), 0600) == 0);
  const std::filesystem::path files[] = {pipe, fixture("cmu/bvh/131_01.bvh")};
  auto r = db->import(files, ImportOptions{});
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  CHECK(r->inserted.size() == 1);
  REQUIRE(r->failures.size() == 1);
  CHECK(r->failures[0].file == pipe.string());
  CHECK(r->failures[0].error.find("not a regular file") != std::string::npos);
}

TEST_CASE("import refuses a file past the readers' byte bound before reading it, and keeps the others") {
  TempDir dir;
  auto db = open_db(dir / "db.mocapdb");
  const auto huge = dir / "huge.bvh";
  { std::ofstream(huge) << "HIERARCHY\n"; }
  std::filesystem::resize_file(huge, io::ReaderLimits{}.max_file_bytes + 1);  // sparse: no disk used
  const std::filesystem::path files[] = {huge, fixture("cmu/bvh/131_01.bvh")};
  auto r = db->import(files, ImportOptions{});
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  CHECK(r->inserted.size() == 1);
  REQUIRE(r->failures.size() == 1);
  CHECK(r->failures[0].file == huge.string());
  CHECK(r->failures[0].error.find("huge.bvh: larger than 2147483648 bytes") != std::string::npos);
}
