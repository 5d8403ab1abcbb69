// salvage_database: a new file from the intact clips of a damaged one. The
// oracle is the undamaged source: every clip kept reads and answers exactly
// as it did there; every clip left out is named with the record at fault.
#include <doctest/doctest.h>

#include <cstdlib>
#include <cstring>
#include <map>
#include <set>

#include "db_test_util.h"
#include "engine/db/format.h"
#include "engine/db/tables.h"
#include "storage/env.h"
#include "storage/keys.h"

using namespace mocapdb;
using namespace mocapdb::dbtest;
using mocapdb::testing::TempDir;

namespace {

// Files beside `dest` that a salvage into it wrote under private names
// (DEST.salvage-PID-N, DEST.snapshot-PID-N and their -lock files).
std::size_t private_files_beside(const std::filesystem::path& dest) {
  std::size_t n = 0;
  const std::string prefix = dest.filename().string() + ".";
  for (const auto& e : std::filesystem::directory_iterator(dest.parent_path()))
    if (e.path().filename().string().rfind(prefix, 0) == 0) ++n;
  return n;
}

// A source with generated BVH clips and the CMU fixtures (an ASF/AMC clip
// among them), tagged at import and after, with a model and an index.
std::filesystem::path make_source(const TempDir& dir) {
  auto file = dir / "source.mocapdb";
  auto db = open_db(file);
  auto clips = generate_clips(dir / "gen", 20, 7);
  for (const auto& f : cmu_files()) clips.push_back(f);
  ImportOptions io;
  io.tags.fixed["set"] = "salvage";
  auto r = db->import(clips, io);
  REQUIRE(r.ok());
  REQUIRE(r->failures.empty());
  REQUIRE(db->build(small_build(300)).ok());
  REQUIRE(db->write([](WriteBatch& b) { return b.set_tag(3, "take", "best"); }).ok());
  return file;
}

// What a user reads of one clip, the embedding state included.
std::string render(const ClipInfo& c) {
  std::string s = std::to_string(c.id) + "|" + c.name + "|" + c.source + "|" + c.format + "|" +
                  std::to_string(c.fps) + "|" + std::to_string(c.frames) + "|" + std::to_string(c.joints) + "|" +
                  std::to_string(c.checksum) + "|" + c.convention + "|" + std::to_string(c.height_m) + "|" +
                  std::to_string(c.imported_unix) + "|" + std::to_string(c.model_version) + "|" +
                  std::to_string(c.embedded_frames) + "|" + std::to_string(c.residual_mean) + "|" +
                  std::to_string(c.trim_begin);
  for (const auto& [k, v] : c.tags) s += "|" + k + "=" + v;
  for (auto j : c.joint_map) s += "," + std::to_string(j);
  return s;
}

// A rendered clip as before any model embedded it (render's fields 12-15).
std::string without_embedding(const std::string& rendered) {
  std::vector<std::string> f;
  std::size_t from = 0;
  for (std::size_t bar; (bar = rendered.find('|', from)) != std::string::npos; from = bar + 1)
    f.push_back(rendered.substr(from, bar - from));
  f.push_back(rendered.substr(from));
  REQUIRE(f.size() >= 15);
  f[11] = "0";
  f[12] = "0";
  f[13] = std::to_string(0.0);
  f[14] = std::to_string(kUnknownTrimBegin);
  std::string out = f[0];
  for (std::size_t i = 1; i < f.size(); ++i) out += "|" + f[i];
  return out;
}

std::map<ClipId, std::string> clips_of(Database& db) {
  auto all = db.clips({});
  REQUIRE(all.ok());
  std::map<ClipId, std::string> out;
  for (const auto& c : *all) out[c.id] = render(c);
  return out;
}

// make_source, then a last commit tagging clip 5: its clips before and
// after that commit, the file's bytes and the newer meta page's offset.
struct TwoCommits {
  std::filesystem::path source;
  std::map<ClipId, std::string> before, after;
  std::string image;
  std::size_t newest = 0;
  std::uint64_t u64_at(std::size_t off) const {
    std::uint64_t v;
    std::memcpy(&v, image.data() + off, 8);
    return v;
  }
};

TwoCommits two_commit_source(const TempDir& dir) {
  TwoCommits t;
  t.source = make_source(dir);
  {
    auto db = open_db(t.source);
    t.before = clips_of(*db);
    REQUIRE(db->write([](WriteBatch& b) { return b.set_tag(5, "late", "yes"); }).ok());  // the last commit
    t.after = clips_of(*db);
  }
  REQUIRE(t.before != t.after);
  t.image = read_file(t.source);
  t.newest = t.u64_at(16 + 128) > t.u64_at(4096 + 16 + 128) ? 0 : 4096;
  return t;
}

// k-NN by id of every clip: (id, distance) per hit.
using Answers = std::map<ClipId, std::vector<std::pair<ClipId, double>>>;
Answers answers_of(Database& db, const std::set<ClipId>& ids, const std::string& mode, std::size_t k = 5) {
  QueryParams qp;
  qp.mode = mode;
  qp.hub_weight = 0;  // by distance: the hub radii are the index's, which the copy does not have
  Answers out;
  for (ClipId id : ids) {
    QueryInput q;
    q.id = id;
    auto r = db.knn(q, k, qp);
    REQUIRE_MESSAGE(r.ok(), r.status().ToString());
    for (const auto& h : r->hits) out[id].emplace_back(h.id, h.distance);
  }
  return out;
}

// Flips a byte a third into each named record ("motion/3", "meta/state") of
// a closed file: inside its payload, so its seal no longer holds.
void damage(const std::filesystem::path& file, const std::vector<std::string>& labels) {
  std::string image = read_file(file);
  std::vector<std::size_t> at;
  {
    auto env = storage::Environment::open(file, storage::EnvOptions{});
    REQUIRE(env.ok());
    auto tables = db::Tables::open_handles(**env);
    REQUIRE(tables.ok());
    auto txn = (*env)->begin_read();
    REQUIRE(txn.ok());
    for (const auto& label : labels) {
      const auto slash = label.find('/');
      const std::string table = label.substr(0, slash), key = label.substr(slash + 1);
      storage::Table handle;
      for (const auto& [name, t] : tables->all())
        if (name == table) handle = t;
      const std::string k = table == "meta" ? key : storage::encode_u64(std::stoull(key));
      auto v = txn->get(handle, k);
      REQUIRE_MESSAGE(v.ok(), label);
      // Every copy: LMDB's free pages may still hold an older one.
      std::size_t pos = image.find(*v);
      REQUIRE_MESSAGE(pos != std::string::npos, label);
      for (; pos != std::string::npos; pos = image.find(*v, pos + 1)) at.push_back(pos + v->size() / 3);
    }
  }
  for (std::size_t p : at) image[p] = static_cast<char>(image[p] ^ 0x5a);
  write_file(file, image);
}

std::set<ClipId> ids_of(const std::map<ClipId, std::string>& m) {
  std::set<ClipId> s;
  for (const auto& [id, _] : m) s.insert(id);
  return s;
}

}  // namespace

TEST_CASE("salvage: an intact database is copied clip for clip, with its model; the copy answers as the source") {
  TempDir dir;
  const auto source = make_source(dir);
  std::map<ClipId, std::string> clips;
  Answers exact;
  {
    auto db = open_db(source);
    clips = clips_of(*db);
    exact = answers_of(*db, ids_of(clips), "exact");
  }
  const std::string image = read_file(source);
  const auto copy = dir / "copy.mocapdb";
  auto r = salvage_database(source, copy);
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  CHECK(r->problems.empty());
  CHECK(r->lost.empty());
  CHECK(r->clips_found == clips.size());
  CHECK(r->clips_salvaged == clips.size());
  CHECK(r->features_recomputed == 0);
  CHECK(r->embeddings_reused == clips.size());
  CHECK(r->model_version == 1);
  CHECK(r->source_format >= db::kFormatSealed);
  CHECK(read_file(source) == image);  // never written
  CHECK(private_files_beside(copy) == 0);

  auto db = open_db(copy);
  auto v = db->verify();
  REQUIRE(v.ok());
  CHECK_MESSAGE(v->ok(), first_problem(*v));
  CHECK(clips_of(*db) == clips);  // ids, names, tags (the later one too), import times, joint maps, embeddings
  const auto copied = answers_of(*db, ids_of(clips), "exact");
  for (const auto& [id, a] : exact) CHECK_MESSAGE(copied.at(id) == a, "clip " << id);
  auto stats = db->stats();
  REQUIRE(stats.ok());
  CHECK(stats->index_version == 0);
  CHECK(stats->erp_weight > 0);  // the distance parameters came along
  // A new clip never takes an id the source handed out.
  const auto extra = generate_clips(dir / "extra", 1, 99);
  auto added = db->import(extra, ImportOptions{});
  REQUIRE(added.ok());
  REQUIRE(added->inserted.size() == 1);
  CHECK(added->inserted[0] > *ids_of(clips).rbegin());
  // The copy's first build adds an index over the kept model.
  auto b = db->build(small_build(300));
  REQUIRE_MESSAGE(b.ok(), b.status().ToString());
  CHECK(b->model_version == 1);
  CHECK(b->index_version == 1);

  SUBCASE("without the model") {
    const auto bare = dir / "bare.mocapdb";
    SalvageOptions o;
    o.keep_model = false;
    auto s = salvage_database(source, bare, o);
    REQUIRE(s.ok());
    CHECK(s->model_version == 0);
    CHECK(s->clips_salvaged == clips.size());
    auto other = open_db(bare);
    auto st = other->stats();
    REQUIRE(st.ok());
    CHECK(st->model_version == 0);
    auto tagged = other->clips({{"set", "salvage"}});
    REQUIRE(tagged.ok());
    CHECK(tagged->size() == clips.size());
  }
}

TEST_CASE("salvage: damaged records cost only their clips; features and embeddings are remade from the motion") {
  TempDir dir;
  const auto source = make_source(dir);
  std::map<ClipId, std::string> clips, names;
  Answers exact;
  {
    auto db = open_db(source);
    clips = clips_of(*db);
    exact = answers_of(*db, ids_of(clips), "exact", 7);  // 5 left after the two lost clips
    auto all = db->clips({});
    REQUIRE(all.ok());
    for (const auto& c : *all) names[c.id] = c.name;
  }
  REQUIRE(clips.size() > 12);
  damage(source, {"motion/3", "clips/7", "features/5", "embeddings/9"});
  {
    auto db = open_db(source, true, true);
    auto v = db->verify();
    REQUIRE(v.ok());
    REQUIRE_FALSE(v->ok());
    // Each damaged record once, as damaged (not also as missing).
    for (const auto& label : {"motion/3", "features/5", "embeddings/9"}) {
      std::size_t named = 0;
      for (const auto& p : v->problems) named += p.find(label) != std::string::npos;
      CHECK_MESSAGE(named == 1, label);
    }
  }
  const auto copy = dir / "copy.mocapdb";
  auto r = salvage_database(source, copy);
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  CHECK(r->problems.empty());
  CHECK(r->clips_found == clips.size());
  CHECK(r->clips_salvaged == clips.size() - 2);
  CHECK(r->features_recomputed == 1);
  CHECK(r->embeddings_reused == clips.size() - 3);  // 9's remade; 3 and 7 lost
  REQUIRE(r->lost.size() == 2);
  CHECK(r->lost[0].id == 3);
  CHECK(r->lost[0].name == names[3]);
  CHECK(r->lost[0].problem.find("motion/3") != std::string::npos);
  CHECK(r->lost[1].id == 7);
  CHECK(r->lost[1].name.empty());  // its clip record is the damage
  CHECK(r->lost[1].problem.find("clips/7") != std::string::npos);

  auto db = open_db(copy);
  auto v = db->verify();
  REQUIRE(v.ok());
  CHECK_MESSAGE(v->ok(), first_problem(*v));
  auto kept = clips_of(*db);
  auto want = clips;
  want.erase(3);
  want.erase(7);
  CHECK(kept == want);  // 5's features and 9's embedding remade equal to what was stored
  // Every kept clip's answer is the source's without the lost clips.
  const auto got = answers_of(*db, ids_of(kept), "exact");
  for (ClipId id : ids_of(kept)) {
    auto want_hits = exact[id];
    std::erase_if(want_hits, [](const auto& h) { return h.first == 3 || h.first == 7; });
    want_hits.resize(std::min<std::size_t>(want_hits.size(), 5));
    CHECK_MESSAGE(got.at(id) == want_hits, "clip " << id);
  }
}

TEST_CASE("salvage: a damaged page costs the clips on it; the salvage reads past it (LMDB's cursors abort there)") {
  TempDir dir;
  const auto source = make_source(dir);
  std::map<ClipId, std::string> clips;
  std::string record;
  std::uint32_t page_size = 0;
  {
    auto db = open_db(source);
    clips = clips_of(*db);
  }
  {
    auto env = storage::Environment::open(source, storage::EnvOptions{});
    REQUIRE(env.ok());
    auto stats = (*env)->stats();
    REQUIRE(stats.ok());
    page_size = stats->page_size;
    for (const auto& t : stats->tables)
      if (t.name == "clips") REQUIRE_MESSAGE(t.leaf_pages >= 3, "the clip table must span pages");
    auto tables = db::Tables::open_handles(**env);
    REQUIRE(tables.ok());
    auto txn = (*env)->begin_read();
    REQUIRE(txn.ok());
    auto v = txn->get(tables->clips, storage::encode_u64(12));
    REQUIRE(v.ok());
    record.assign(v->data(), v->size());
  }
  // The leaf page holding clip 12's record loses its page type (every page
  // holding a copy: LMDB's free pages may keep an older one).
  std::string image = read_file(source);
  std::size_t pos = image.find(record);
  REQUIRE(pos != std::string::npos);
  for (; pos != std::string::npos; pos = image.find(record, pos + 1)) {
    const std::size_t page = pos / page_size * page_size;
    image[page + 10] = 0;  // mp_flags (after mp_pgno and mp_pad): neither branch nor leaf
    image[page + 11] = 0;
  }
  write_file(source, image);
  {
    // The other commands name the page (LMDB's cursors would abort on it).
    auto db = open_db(source, true, true);
    auto v = db->verify();
    REQUIRE(v.ok());
    REQUIRE_FALSE(v->ok());
    CHECK(v->problems.front().find("clips: page") != std::string::npos);
    QueryInput q;
    q.id = 1;
    auto k = db->knn(q, 3, QueryParams{});
    REQUIRE_FALSE(k.ok());
    CHECK(k.status().IsCorruption());
    CHECK(k.status().ToString().find("clips: page") != std::string::npos);
  }

  const auto copy = dir / "copy.mocapdb";
  auto r = salvage_database(source, copy);
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  REQUIRE_FALSE(r->lost.empty());
  std::set<ClipId> lost;
  for (const auto& l : r->lost) {
    lost.insert(l.id);
    CHECK(l.problem.find("clips/" + std::to_string(l.id)) != std::string::npos);
  }
  CHECK(lost.count(12));
  CHECK(*lost.rbegin() - *lost.begin() + 1 == lost.size());  // one page: a run of ids
  CHECK(lost.size() < clips.size() / 2);
  CHECK(r->clips_salvaged + lost.size() == clips.size());
  auto db = open_db(copy);
  auto v = db->verify();
  REQUIRE(v.ok());
  CHECK_MESSAGE(v->ok(), first_problem(*v));
  auto want = clips;
  for (ClipId id : lost) want.erase(id);
  CHECK(clips_of(*db) == want);
}

TEST_CASE("salvage: damaged meta records lose the model, not the clips") {
  TempDir dir;
  const auto source = make_source(dir);
  std::size_t count = 0;
  {
    auto db = open_db(source);
    count = clips_of(*db).size();
  }
  damage(source, {"meta/state"});
  {
    Options o;
    o.read_only = true;
    CHECK_FALSE(Database::open(source, o).ok());  // the damage that stops every other command
  }
  const auto copy = dir / "copy.mocapdb";
  auto r = salvage_database(source, copy);
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  REQUIRE(r->problems.size() == 1);
  CHECK(r->problems[0].find("meta/state") != std::string::npos);
  CHECK(r->model_version == 0);
  CHECK(r->lost.empty());
  CHECK(r->clips_salvaged == count);
  auto db = open_db(copy);
  auto v = db->verify();
  REQUIRE(v.ok());
  CHECK_MESSAGE(v->ok(), first_problem(*v));
  auto b = db->build(small_build(300));
  REQUIRE_MESSAGE(b.ok(), b.status().ToString());
  CHECK(b->clips_embedded == count);
  // No id the source handed out is given again (the state's next id is lost with it).
  const auto extra = generate_clips(dir / "extra", 1, 99);
  auto added = db->import(extra, ImportOptions{});
  REQUIRE(added.ok());
  REQUIRE(added->inserted.size() == 1);
  CHECK(added->inserted[0] > count);
}

TEST_CASE("salvage: refusals and failures leave no file and the source as it was") {
  TempDir dir;
  const auto source = make_source(dir);
  const std::string image = read_file(source);
  SUBCASE("the copy exists") {
    write_file(dir / "taken.mocapdb", "x");
    auto r = salvage_database(source, dir / "taken.mocapdb");
    REQUIRE_FALSE(r.ok());
    CHECK(r.status().code() == Status::Code::kAlreadyExists);
    CHECK(read_file(dir / "taken.mocapdb") == "x");
  }
  SUBCASE("files beside the copy named as an older salvage's leftovers are never touched") {
    // Before private names, salvage removed DEST.salvage-tmp and DEST.meta-tmp
    // first: a second salvage into the same destination lost the first's.
    for (const char* suffix : {".meta-tmp", ".salvage-tmp", ".salvage-1-1", ".snapshot-1-1"})
      write_file(dir / ("x.mocapdb" + std::string(suffix)), "theirs");
    auto r = salvage_database(source, dir / "x.mocapdb");
    REQUIRE_MESSAGE(r.ok(), r.status().ToString());
    for (const char* suffix : {".meta-tmp", ".salvage-tmp", ".salvage-1-1", ".snapshot-1-1"})
      CHECK(read_file(dir / ("x.mocapdb" + std::string(suffix))) == "theirs");
    CHECK(private_files_beside(dir / "x.mocapdb") == 4);
  }
  SUBCASE("no such folder, no such source, the source itself") {
    CHECK(salvage_database(source, dir / "none" / "copy.mocapdb").status().IsNotFound());
    CHECK(salvage_database(dir / "missing.mocapdb", dir / "copy.mocapdb").status().IsNotFound());
    CHECK_FALSE(std::filesystem::exists(dir / "copy.mocapdb"));
  }
  SUBCASE("a write of the copy fails midway") {
    SalvageOptions o;
    o.batch_bytes = 1;  // one clip per transaction: init, model, clip 1 commit; clip 2's fails
    ::setenv("MOCAPDB_FAULT", "commit_fail_after=3", 1);
    auto r = salvage_database(source, dir / "copy.mocapdb", o);
    ::unsetenv("MOCAPDB_FAULT");
    REQUIRE_FALSE(r.ok());
    CHECK(r.status().ToString().find("injected commit failure") != std::string::npos);
    CHECK_FALSE(std::filesystem::exists(dir / "copy.mocapdb"));
    CHECK(private_files_beside(dir / "copy.mocapdb") == 0);
  }
  SUBCASE("a full map midway reruns the transaction without counting a clip twice") {
    SalvageOptions o;
    ::setenv("MOCAPDB_FAULT", "map_full_at_put=12", 1);
    auto r = salvage_database(source, dir / "copy.mocapdb", o);
    ::unsetenv("MOCAPDB_FAULT");
    REQUIRE_MESSAGE(r.ok(), r.status().ToString());
    CHECK(r->lost.empty());
    auto db = open_db(dir / "copy.mocapdb");
    CHECK(clips_of(*db).size() == r->clips_salvaged);
  }
  CHECK(read_file(source) == image);
}

TEST_CASE("salvage: a damaged LMDB meta page: the last commit mended, or the one before it") {
  TempDir dir;
  const TwoCommits t = two_commit_source(dir);
  const auto& [source, before, after, image, newest] = t;
  const auto salvaged = [&](std::size_t off, std::uint32_t value) {
    std::string bytes = image;
    std::memcpy(bytes.data() + off, &value, sizeof value);
    write_file(source, bytes);
    REQUIRE_FALSE(Database::open(source, Options{}).ok());  // LMDB would not open it (or open it wrongly)
    auto r = salvage_database(source, dir / "copy.mocapdb");
    REQUIRE_MESSAGE(r.ok(), r.status().ToString());
    CHECK(read_file(source) == bytes);
    CHECK(private_files_beside(dir / "copy.mocapdb") == 0);
    CHECK(r->lost.empty());
    REQUIRE(r->problems.size() == 1);
    CHECK(r->meta_page_used >= 0);
    auto db = open_db(dir / "copy.mocapdb");
    auto clips = clips_of(*db);
    return std::pair{*r, clips};
  };
  SUBCASE("the newer page's mark: nothing lost") {
    auto [r, clips] = salvaged(newest + 16, 0);
    CHECK(r.meta_page_used == static_cast<int>(newest / 4096));
    CHECK(r.problems[0].find("the last commit, nothing lost") != std::string::npos);
    CHECK(clips == after);
  }
  SUBCASE("the newer page's catalog root past the file: the commit before the tag") {
    auto [r, clips] = salvaged(newest + 16 + 24 + 48 + 40, 0x7fffffff);
    CHECK(r.meta_page_used == static_cast<int>((4096 - newest) / 4096));
    CHECK_MESSAGE(r.problems[0].find("is not in the copy") != std::string::npos, r.problems[0]);
    CHECK(clips == before);
  }
  if (std::filesystem::exists(cli_binary())) {
    // verify names the damage and points at salvage, exit 3 (a finding, not a failure to run).
    std::string bytes = image;
    std::memset(bytes.data() + newest + 16, 0, 4);
    write_file(source, bytes);
    std::filesystem::remove(dir / "copy.mocapdb");
    std::filesystem::remove(dir / "copy.mocapdb-lock");
    std::string out, err;
    CHECK(run_cli(dir.path(), {"verify", source.string()}, out, &err) == 3);
    CHECK(out.find("lacks LMDB's mark") != std::string::npos);
    CHECK(out.find("mocapdb salvage") != std::string::npos);
    CHECK(run_cli(dir.path(), {"verify", source.string(), "--json"}, out, &err) == 3);
    CHECK(out.find("\"ok\":false") != std::string::npos);
    CHECK(run_cli(dir.path(), {"salvage", source.string(), (dir / "copy.mocapdb").string()}, out, &err) == 3);
    CHECK(out.find("nothing lost") != std::string::npos);
    CHECK(run_cli(dir.path(), {"verify", (dir / "copy.mocapdb").string()}, out, &err) == 0);
  }
}

TEST_CASE("salvage: a file cut short loses the clips past its end; one whose newest catalog is damaged, the last commit") {
  TempDir dir;
  const TwoCommits t = two_commit_source(dir);
  const auto& [source, before, after, image, newest] = t;
  const auto copy = dir / "copy.mocapdb";
  SUBCASE("cut short: what is read equals the source, every other clip named") {
    // Two thirds of the file cut: trees reach past the end, the open refuses it.
    const std::string cut = image.substr(0, image.size() / 3 / 4096 * 4096);
    write_file(source, cut);
    auto refused = Database::open(source, Options{});
    REQUIRE_FALSE(refused.ok());
    CHECK(refused.status().IsCorruption());  // a tree past the end, or a root (a meta page's damage)
    auto r = salvage_database(source, copy);
    REQUIRE_MESSAGE(r.ok(), r.status().ToString());
    CHECK(read_file(source) == cut);
    CHECK(private_files_beside(dir / "copy.mocapdb") == 0);
    CHECK(r->bytes_missing > 0);
    CHECK(r->bytes_missing <= image.size() - cut.size() + 64 * 4096);
    REQUIRE_FALSE(r->problems.empty());
    CHECK_MESSAGE(r->problems[0].find("what lay there is lost") != std::string::npos, r->problems[0]);
    CHECK(r->problems[0].find("nothing lost") == std::string::npos);
    std::set<ClipId> lost;
    for (const auto& l : r->lost) lost.insert(l.id);
    CHECK(r->clips_salvaged + lost.size() == after.size());
    auto db = open_db(copy);
    auto v = db->verify();
    REQUIRE(v.ok());
    CHECK_MESSAGE(v->ok(), first_problem(*v));
    // Every clip salvaged reads as in one of the two last snapshots (the tag is the last commit's).
    const auto got = clips_of(*db);
    CHECK(got.size() == r->clips_salvaged);
    for (const auto& [id, text] : got) {
      CAPTURE(id);
      CHECK_FALSE(lost.count(id));
      // Without the model (its record on a missing page) the copy's clips are not embedded yet.
      const auto as_read = [&](const std::string& rendered) { return r->model_version != 0 ? rendered : without_embedding(rendered); };
      CHECK_MESSAGE((text == as_read(after.at(id)) || text == as_read(before.at(id))), text);
    }
  }
  SUBCASE("the newest snapshot's table catalog damaged (the meta pages whole): the commit before the tag") {
    std::string bytes = image;
    const std::uint64_t root = t.u64_at(newest + 16 + 24 + 48 + 40);
    std::memset(bytes.data() + root * 4096, 0, 4096);
    write_file(source, bytes);
    REQUIRE_FALSE(Database::open(source, Options{}).ok());
    auto r = salvage_database(source, copy);
    REQUIRE_MESSAGE(r.ok(), r.status().ToString());
    CHECK(r->meta_damage.empty());
    CHECK(r->open_damage.find("the table catalog") != std::string::npos);
    CHECK(r->meta_page_used == static_cast<int>((4096 - newest) / 4096));
    CHECK(r->bytes_missing == 0);
    CHECK(r->lost.empty());
    REQUIRE(r->problems.size() == 1);
    CHECK_MESSAGE(r->problems[0].find("not in the copy") != std::string::npos, r->problems[0]);
    auto db = open_db(copy);
    CHECK(clips_of(*db) == before);
  }
  SUBCASE("both snapshots' catalogs damaged: the open's refusal, no copy") {
    std::string bytes = image;
    for (std::size_t meta : {std::size_t{0}, std::size_t{4096}})
      std::memset(bytes.data() + t.u64_at(meta + 16 + 24 + 48 + 40) * 4096, 0, 4096);
    write_file(source, bytes);
    auto r = salvage_database(source, copy);
    REQUIRE_FALSE(r.ok());
    CHECK(r.status().IsCorruption());
    CHECK(r.status().ToString().find("no snapshot of it could be restored") != std::string::npos);
    CHECK_FALSE(std::filesystem::exists(copy));
    CHECK(private_files_beside(dir / "copy.mocapdb") == 0);
    CHECK(read_file(source) == bytes);
  }
}

TEST_CASE("salvage: the CLI writes the copy, names what was lost and exits 3") {
  if (!std::filesystem::exists(cli_binary())) return;  // the tool is not built in this tree
  TempDir dir;
  const auto source = make_source(dir);
  damage(source, {"motion/4"});
  std::string out, err;
  const int rc = run_cli(dir.path(), {"salvage", source.string(), (dir / "copy.mocapdb").string()}, out, &err);
  CHECK(rc == 3);
  CHECK(out.find("lost: clip 4 (") != std::string::npos);
  CHECK(out.find("motion/4") != std::string::npos);
  CHECK(out.find("salvaged ") != std::string::npos);
  CHECK(err.find("1 clip lost") != std::string::npos);
  CHECK(std::filesystem::exists(dir / "copy.mocapdb"));
  const int again = run_cli(dir.path(), {"salvage", source.string(), (dir / "copy.mocapdb").string(), "--json"}, out, &err);
  CHECK(again == 1);
  CHECK(err.find("already exists") != std::string::npos);
}

TEST_CASE("a damaged embedding or index record leaves the clips listed (from their records); queries name it") {
  TempDir dir;
  const auto source = make_source(dir);
  std::map<ClipId, std::string> clips;
  std::uint64_t frames = 0;
  {
    auto db = open_db(source);
    clips = clips_of(*db);
    auto st = db->stats();
    REQUIRE(st.ok());
    CHECK(st->search_state_problem.empty());
    frames = st->frames;
  }
  damage(source, {"embeddings/6"});
  auto db = open_db(source, true, true);
  QueryInput q;
  q.id = 2;
  auto k = db->knn(q, 3, QueryParams{});
  REQUIRE_FALSE(k.ok());
  CHECK(k.status().ToString().find("embeddings/6") != std::string::npos);
  auto listed = clips_of(*db);
  REQUIRE(listed.size() == clips.size());
  for (const auto& [id, row] : clips)
    if (id != 6) CHECK_MESSAGE(listed.at(id) == row, "clip " << id);
  // stats: the counts from the clip records, the problem named.
  auto st = db->stats();
  REQUIRE_MESSAGE(st.ok(), st.status().ToString());
  CHECK(st->clips == clips.size());
  CHECK(st->frames == frames);
  CHECK(st->model_version > 0);
  CHECK(st->search_state_problem.find("embeddings/6") != std::string::npos);
  CHECK_FALSE(st->tag_counts.empty());
  auto six = db->clip(6);
  REQUIRE(six.ok());
  CHECK(six->model_version == 0);  // its embedding's fields unknown, and said to be
  CHECK_MESSAGE(six->embedding_problem.find("embeddings/6") != std::string::npos, six->embedding_problem);
  CHECK(clips.at(6).rfind("6|" + six->name + "|", 0) == 0);  // the record itself as stored
  auto two = db->clip(2);
  REQUIRE(two.ok());
  CHECK(render(*two) == clips.at(2));
  CHECK(two->embedding_problem.empty());
  auto all = db->clips({});
  REQUIRE(all.ok());
  for (const auto& c : *all) CHECK_MESSAGE(c.embedding_problem.empty() == (c.id != 6), "clip " << c.id);
  if (!std::filesystem::exists(cli_binary())) return;  // the tool is not built in this tree
  // The CLI lists and shows every clip and names the damaged one on stderr (exit 0, as for a damaged motion).
  db.reset();
  std::string out, err;
  CHECK(run_cli(dir.path(), {"ls", source.string()}, out, &err) == 0);
  CHECK(out.find(std::to_string(clips.size()) + " clips") != std::string::npos);
  CHECK_MESSAGE(err.find("1 clip(s) listed whose embedding record cannot be read") != std::string::npos, err);
  CHECK(run_cli(dir.path(), {"ls", source.string(), "--json"}, out, &err) == 0);
  CHECK(out.find("\"embedding_problem\"") != std::string::npos);
  CHECK(run_cli(dir.path(), {"show", source.string(), "6", "2"}, out, &err) == 0);
  CHECK(out.find("\"id\": 2") != std::string::npos);  // the clip after the damaged one shown too
  CHECK(err.find("show 6: its embedding record cannot be read") != std::string::npos);
  CHECK(run_cli(dir.path(), {"show", source.string(), "2"}, out, &err) == 0);
  CHECK(err.find("cannot be read") == std::string::npos);
}
