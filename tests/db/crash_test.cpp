// Engine-level crash harness: a child process imports (embeds + indexes),
// removes and rebuilds while the parent SIGKILLs it at a random moment.
// After every kill the database must open, verify clean, hold every clip
// whose commit returned (same checksum, same exported BVH) and none that was
// removed; the one operation in flight is all or nothing.
//
// MOCAPDB_CRASH_TRIALS=N (default 100; 30 with MOCAPDB_QUICK) and MOCAPDB_CRASH_SEED=S (default:
// random, printed) select the run; a failure message names seed and trial.
#include <doctest/doctest.h>

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <set>
#include <thread>

#include "db_test_util.h"
#include "engine/db/format.h"
#include "engine/db/index_store.h"
#include "engine/db/records.h"
#include "engine/db/tables.h"
#include "storage/env.h"
#include "storage/keys.h"

using namespace mocapdb;
using namespace mocapdb::dbtest;
using mocapdb::testing::TempDir;

namespace {

using Clock = std::chrono::steady_clock;

std::uint64_t env_u64(const char* name, std::uint64_t fallback) {
  const char* v = std::getenv(name);
  return v && *v ? std::strtoull(v, nullptr, 10) : fallback;
}

// Append-only operation log written by the child. "B <op> <arg>" before an
// operation, "C <op> <arg> <value>" once its commit returned (fsynced).
class OpLog {
 public:
  explicit OpLog(const std::filesystem::path& file)
      : fd_(::open(file.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644)) {}
  bool ok() const { return fd_ >= 0; }
  void line(const std::string& text, bool sync) {
    std::string l = text + "\n";
    if (::write(fd_, l.data(), l.size()) != static_cast<ssize_t>(l.size())) ::_exit(30);
    if (sync && ::fdatasync(fd_) != 0) ::_exit(31);
  }

 private:
  int fd_;
};

struct ChildPlan {
  std::filesystem::path db, log;
  const std::vector<std::filesystem::path>* pool = nullptr;
  std::uint64_t seed = 0;
  bool builds = false;      // also retrain / reindex in this trial
  std::string fault;        // MOCAPDB_FAULT script, or empty
};

std::string name_of(const std::filesystem::path& p) { return p.stem().string(); }

[[noreturn]] void child_main(const ChildPlan& plan) {
  if (!plan.fault.empty()) ::setenv("MOCAPDB_FAULT", plan.fault.c_str(), 1);
  OpLog log(plan.log);
  if (!log.ok()) ::_exit(20);
  Options o;
  o.no_sync = false;  // the durability claim needs fsync on commit
  o.threads = 1;
  auto opened = Database::open(plan.db, o);
  if (!opened.ok()) ::_exit(21);
  Database& db = **opened;
  auto listed = db.clips();
  if (!listed.ok()) ::_exit(22);
  std::map<std::string, ClipId> present;  // generated clips only
  for (const auto& c : *listed)
    if (c.name.rfind("gen_", 0) == 0) present[c.name] = c.id;
  log.line("S", false);
  std::mt19937_64 rng(plan.seed);
  ImportOptions io;
  io.jobs = 1;
  io.tags.fixed["origin"] = "generated";
  io.tags.name_pattern = "gen_{n}";
  const auto& pool = *plan.pool;
  for (int op = 0; op < 1000; ++op) {
    std::uint64_t r = rng() % 100;
    if (plan.builds && r < 6) {
      BuildOptions b = small_build();
      const bool retrain = r < 3;
      b.retrain = retrain;
      b.reindex = !retrain;
      b.index_only = !retrain;
      const char* tag = retrain ? "T" : "X";
      log.line(std::string("B ") + tag + " -", false);
      auto built = db.build(b);
      if (!built.ok()) ::_exit(23);
      log.line(std::string("C ") + tag + " - " +
                   std::to_string(retrain ? built->model_version : built->index_version), true);
    } else if (r < 25 && !present.empty()) {
      auto it = std::next(present.begin(), static_cast<long>(rng() % present.size()));
      log.line("B R " + it->first, false);
      if (!db.remove(it->second).ok()) ::_exit(24);
      log.line("C R " + it->first + " 0", true);
      present.erase(it);
    } else {
      const auto& file = pool[rng() % pool.size()];
      if (present.count(name_of(file))) continue;
      log.line("B I " + name_of(file), false);
      std::vector<std::filesystem::path> one{file};
      auto rep = db.import(one, io);
      if (!rep.ok() || rep->inserted.size() != 1) ::_exit(25);
      log.line("C I " + name_of(file) + " " + std::to_string(rep->inserted[0]), true);
      present[name_of(file)] = rep->inserted[0];
    }
  }
  ::_exit(0);
}

struct LoggedOp {
  char phase = 0, op = 0;
  std::string arg;
  std::uint64_t value = 0;
};

std::vector<LoggedOp> read_log(const std::filesystem::path& file) {
  std::vector<LoggedOp> ops;
  std::istringstream in(read_file(file));
  std::string line;
  while (std::getline(in, line)) {
    if (line == "S" || line.size() < 4) continue;
    LoggedOp op;
    op.phase = line[0];
    op.op = line[2];
    std::istringstream fields(line.substr(4));
    fields >> op.arg >> op.value;
    ops.push_back(op);
  }
  return ops;
}

// What the parent knows: which generated clips must exist, the model and
// index versions, and the expected export of each clip (from a reference
// database that imported the same file without any crash).
struct Expectation {
  std::map<std::string, bool> present;  // name -> must exist
  std::uint32_t model_version = 0, index_version = 0;
  std::map<std::string, std::uint64_t> export_hash;
};

class Reference {
 public:
  explicit Reference(const std::filesystem::path& file) : db_(open_db(file)) {}
  std::uint64_t export_hash(const std::filesystem::path& clip, Expectation& e) {
    auto it = e.export_hash.find(name_of(clip));
    if (it != e.export_hash.end()) return it->second;
    std::vector<std::filesystem::path> one{clip};
    auto rep = db_->import(one, ImportOptions{});
    REQUIRE_MESSAGE(rep.ok(), rep.status().ToString());
    REQUIRE(rep->inserted.size() == 1);
    auto text = db_->export_bvh(rep->inserted[0]);
    REQUIRE_MESSAGE(text.ok(), text.status().ToString());
    return e.export_hash[name_of(clip)] = fnv1a(*text);
  }

 private:
  std::unique_ptr<Database> db_;
};

struct TrialOutcome {
  std::string failure;  // empty when the trial passed
  bool killed_mid_op = false;
  char in_flight_op = 0;  // 'I', 'R', 'T', 'X' when killed inside one
  std::size_t committed = 0;
};

#define TRIAL_CHECK(cond, what)          \
  do {                                   \
    if (!(cond)) {                       \
      out.failure = std::string(what);   \
      return out;                        \
    }                                    \
  } while (0)

TrialOutcome check_after_kill(const std::filesystem::path& file, const std::vector<LoggedOp>& ops,
                              const std::map<std::string, std::filesystem::path>& by_name, Reference& ref,
                              Expectation& e) {
  TrialOutcome out;
  const LoggedOp* in_flight = nullptr;
  std::set<std::string> touched;
  for (const auto& op : ops) {
    if (op.phase == 'B') {
      in_flight = &op;
      continue;
    }
    in_flight = nullptr;
    ++out.committed;
    if (op.op == 'I' || op.op == 'R') {
      e.present[op.arg] = op.op == 'I';
      touched.insert(op.arg);
    }
    if (op.op == 'T') e.model_version = static_cast<std::uint32_t>(op.value);
    if (op.op == 'X') e.index_version = static_cast<std::uint32_t>(op.value);
  }
  out.killed_mid_op = in_flight != nullptr;
  if (in_flight) out.in_flight_op = in_flight->op;
  Options o;
  o.no_sync = false;
  o.threads = 1;
  auto opened = Database::open(file, o);
  TRIAL_CHECK(opened.ok(), "open: " + opened.status().ToString());
  Database& db = **opened;
  auto v = db.verify();
  TRIAL_CHECK(v.ok(), "verify: " + v.status().ToString());
  TRIAL_CHECK(v->ok(), "verify: " + first_problem(*v) + " (" + std::to_string(v->problems.size()) + " problems)");
  auto st = db.stats();
  TRIAL_CHECK(st.ok(), "stats: " + st.status().ToString());
  const bool build_in_flight = in_flight && (in_flight->op == 'T' || in_flight->op == 'X');
  TRIAL_CHECK(st->model_version == e.model_version || (build_in_flight && st->model_version > e.model_version),
              "model version " + std::to_string(st->model_version) + ", committed " +
                  std::to_string(e.model_version));
  e.model_version = st->model_version;
  e.index_version = st->index_version;
  auto clips = db.clips();
  TRIAL_CHECK(clips.ok(), "clips: " + clips.status().ToString());
  std::map<std::string, const ClipInfo*> seen;
  for (const auto& c : *clips) seen[c.name] = &c;
  for (const auto& [name, path] : by_name) {
    const bool is = seen.count(name) > 0;
    const bool flight = in_flight && in_flight->arg == name;
    const bool want = e.present.count(name) ? e.present[name] : false;
    TRIAL_CHECK(is == want || flight, name + (is ? " present but not committed" : " committed but missing"));
    e.present[name] = is;
    if (!is) continue;
    const ClipInfo& c = *seen[name];
    TRIAL_CHECK(c.checksum == fnv1a(read_file(path)), name + ": checksum differs from the file");
    TRIAL_CHECK(c.model_version == e.model_version, name + ": not embedded with the current model");
    if (touched.count(name) || flight) {
      auto text = db.export_bvh(c.id);
      TRIAL_CHECK(text.ok(), name + " export: " + text.status().ToString());
      TRIAL_CHECK(fnv1a(*text) == ref.export_hash(path, e), name + ": exported BVH differs");
    }
  }
  // The index answers and only names existing clips.
  QueryInput q;
  q.id = clips->front().id;
  auto hits = db.knn(q, 5, QueryParams{});
  TRIAL_CHECK(hits.ok(), "knn: " + hits.status().ToString());
  for (const auto& h : hits->hits) TRIAL_CHECK(seen.count(h.name), "knn names a missing clip " + h.name);
  return out;
}

std::filesystem::path make_base(const TempDir& dir, std::vector<std::filesystem::path>& pool) {
  pool = generate_clips(dir / "pool", 160, 7);
  auto base = dir / "base.mocapdb";
  auto db = open_db(base);
  auto rep = db->import(cmu_files(), ImportOptions{});
  REQUIRE_MESSAGE(rep.ok(), rep.status().ToString());
  auto built = db->build(small_build());
  REQUIRE_MESSAGE(built.ok(), built.status().ToString());
  return base;
}

// Forks the child, kills it after `delay`, reaps it. Returns true when the
// signal (ours or the fault script's) ended it, false when it exited.
bool run_child(const ChildPlan& plan, std::chrono::microseconds delay, int* exit_code) {
  std::fflush(nullptr);
  pid_t pid = ::fork();
  REQUIRE(pid >= 0);
  if (pid == 0) child_main(plan);
  std::this_thread::sleep_for(delay);
  ::kill(pid, SIGKILL);
  int status = 0;
  REQUIRE(::waitpid(pid, &status, 0) == pid);
  *exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return WIFSIGNALED(status);
}

}  // namespace

TEST_CASE("crash: SIGKILL during import, remove and rebuild leaves only whole committed clips") {
  // MOCAPDB_QUICK (the sanitizer CI job, ~5x slower): 30; the release job runs 100.
  const std::uint64_t trials = env_u64("MOCAPDB_CRASH_TRIALS", std::getenv("MOCAPDB_QUICK") ? 30 : 100);
  const std::uint64_t seed = env_u64("MOCAPDB_CRASH_SEED", std::random_device{}());
  TempDir dir;
  std::vector<std::filesystem::path> pool;
  auto file = make_base(dir, pool);
  std::map<std::string, std::filesystem::path> by_name;
  for (const auto& p : pool) by_name[name_of(p)] = p;
  Reference ref(dir / "reference.mocapdb");
  Expectation e;
  {
    auto db = open_db(file);
    auto st = db->stats();
    REQUIRE(st.ok());
    e.model_version = st->model_version;
    e.index_version = st->index_version;
  }
  std::mt19937_64 rng(seed);
  std::size_t failures = 0, mid_op = 0, committed = 0, exited = 0;
  std::map<char, int> mid_by_op;
  const auto t0 = Clock::now();
  for (std::uint64_t t = 0; t < trials; ++t) {
    ChildPlan plan;
    plan.db = file;
    plan.log = dir / ("log_" + std::to_string(t));
    plan.pool = &pool;
    plan.seed = rng();
    plan.builds = t % 4 == 3;
    if (t % 10 == 7) plan.fault = (rng() % 2 ? "kill_after_commit=" : "kill_before_commit=") + std::to_string(1 + rng() % 4);
    // Open costs ~20 ms, an insert ~10-40 ms, a rebuild longer: the kill lands
    // anywhere from the open to several operations in.
    auto delay = std::chrono::microseconds(rng() % (plan.builds ? 900000 : 300000));
    int code = 0;
    if (!run_child(plan, delay, &code)) {
      ++exited;
      if (code != 0) {
        ++failures;
        MESSAGE("seed " << seed << " trial " << t << ": child failed with exit code " << code);
        continue;
      }
    }
    TrialOutcome o = check_after_kill(file, read_log(plan.log), by_name, ref, e);
    mid_op += o.killed_mid_op;
    if (o.killed_mid_op) ++mid_by_op[o.in_flight_op];
    committed += o.committed;
    if (!o.failure.empty()) {
      ++failures;
      MESSAGE("seed " << seed << " trial " << t << ": " << o.failure);
    }
  }
  const double seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  std::string by_op;
  for (const auto& [op, n] : mid_by_op) by_op += std::string(1, op) + ":" + std::to_string(n) + " ";
  MESSAGE("crash harness: " << trials << " trials, " << failures << " failures, seed " << seed << ", " << committed
                            << " commits logged, " << mid_op << " kills inside an operation (" << by_op
                            << "; I insert, R remove, T retrain, X reindex), " << exited
                            << " children exited, " << seconds << " s");
  CHECK_MESSAGE(failures == 0, "seed " << seed);
}

namespace {

// A database with a model and an index whose file the test then edits
// through the raw storage layer, planting a half-inserted clip.
struct Planted {
  TempDir dir;
  std::filesystem::path file = dir / "db.mocapdb";
  ClipId victim = 0;
  Planted() {
    auto db = open_db(file);
    auto rep = db->import(generate_clips(dir / "clips", 8, 3), ImportOptions{});
    REQUIRE(rep.ok());
    BuildOptions b = small_build();
    b.sample_frames = 100;
    auto built = db->build(b);
    REQUIRE_MESSAGE(built.ok(), built.status().ToString());
    victim = rep->inserted[3];
    auto v = db->verify();
    REQUIRE(v.ok());
    REQUIRE(v->ok());
  }
  // Runs `edit` in one raw write transaction on the closed database.
  void edit(const std::function<Status(storage::WriteTxn&, const db::Tables&)>& fn) {
    auto env = storage::Environment::open(file, storage::EnvOptions{});
    REQUIRE(env.ok());
    auto t = db::Tables::open(**env);
    REQUIRE(t.ok());
    Status s = (*env)->write([&](storage::WriteTxn& w) { return fn(w, *t); });
    REQUIRE_MESSAGE(s.ok(), s.ToString());
  }
  // verify's problems, which must name `expected`.
  void expect_problem(const std::string& expected) {
    auto db = open_db(file);
    auto v = db->verify();
    REQUIRE(v.ok());
    bool named = false;
    for (const auto& p : v->problems) named |= p.find(expected) != std::string::npos;
    CHECK_MESSAGE(named, "expected a problem naming '" << expected << "', got: " << first_problem(*v));
  }
};

}  // namespace

TEST_CASE("crash: an index whose header record is missing is rebuilt by build and reported as damaged") {
  Planted p;
  p.edit([&](storage::WriteTxn& w, const db::Tables& t) { return w.del(t.index, db::kIndexCurrent); });
  auto db = open_db(p.file);
  BuildOptions b = small_build();
  b.sample_frames = 100;
  auto built = db->build(b);
  REQUIRE_MESSAGE(built.ok(), built.status().ToString());
  CHECK(built->index_damaged);  // before: build failed with the header's NotFound, which no command mended
  CHECK(built->index_version == 2);
  auto v = db->verify();
  REQUIRE(v.ok());
  CHECK_MESSAGE(v->ok(), first_problem(*v));
  auto again = db->build(b);
  REQUIRE(again.ok());
  CHECK_FALSE(again->index_damaged);
}

TEST_CASE("crash: verify names every kind of half-inserted clip") {
  const auto id_key = [](ClipId id) { return storage::encode_u64(id); };
  // Rewrites the victim's clip record after `change`.
  const auto edit_clip = [&](Planted& p, const std::function<Status(ClipInfo&)>& change) {
    p.edit([&](storage::WriteTxn& w, const db::Tables& t) -> Status {
      auto bytes = w.get(t.clips, id_key(p.victim));
      if (!bytes.ok()) return bytes.status();
      auto c = db::decode_clip(*bytes, "clips");
      if (!c.ok()) return c.status();
      MOCAPDB_RETURN_IF_ERROR(change(*c));
      return w.put(t.clips, id_key(p.victim), db::encode_clip(*c, 0));
    });
  };
  SUBCASE("clip without motion") {
    Planted p;
    p.edit([&](storage::WriteTxn& w, const db::Tables& t) { return w.del(t.motion, id_key(p.victim)); });
    p.expect_problem("motion/" + std::to_string(p.victim) + ": missing");
  }
  SUBCASE("clip without features") {
    Planted p;
    p.edit([&](storage::WriteTxn& w, const db::Tables& t) { return w.del(t.features, id_key(p.victim)); });
    p.expect_problem("features/" + std::to_string(p.victim) + ": missing");
  }
  SUBCASE("clip without embedding") {
    Planted p;
    p.edit([&](storage::WriteTxn& w, const db::Tables& t) { return w.del(t.embeddings, id_key(p.victim)); });
    p.expect_problem("embeddings/" + std::to_string(p.victim) + ": missing");
  }
  SUBCASE("clip without index row") {
    Planted p;
    p.edit([&](storage::WriteTxn& w, const db::Tables& t) { return w.del(t.refdist, id_key(p.victim)); });
    p.expect_problem("refdist/" + std::to_string(p.victim));
  }
  SUBCASE("motion, embedding and index row without their clip record") {
    Planted p;
    p.edit([&](storage::WriteTxn& w, const db::Tables& t) { return w.del(t.clips, id_key(p.victim)); });
    p.expect_problem("motion/" + std::to_string(p.victim) + ": no such clip");
    p.expect_problem("embeddings/" + std::to_string(p.victim) + ": no such clip");
    p.expect_problem("refdist/" + std::to_string(p.victim));
    p.expect_problem("clip_count");
  }
  SUBCASE("clip missing from its checksum and tag entries") {
    Planted p;
    p.edit([&](storage::WriteTxn& w, const db::Tables& t) -> Status {
      auto c = w.cursor(t.checksums);
      std::string key;
      for (bool ok = c.first(); ok; ok = c.next())
        if (storage::load_u64_be(c.value()) == p.victim) key = std::string(c.key());
      if (key.empty()) return Status::NotFound("no checksum entry");
      return w.del(t.checksums, key);
    });
    p.expect_problem("checksums: clip " + std::to_string(p.victim));
  }
  SUBCASE("a FAR/NEAR set entry for a clip that has no row") {
    Planted p;
    p.edit([&](storage::WriteTxn& w, const db::Tables& t) -> Status {
      MOCAPDB_RETURN_IF_ERROR(w.del(t.refdist, id_key(p.victim)));
      for (std::uint32_t ref = 0; ref < 4; ++ref) {
        Status s = w.put(t.far, storage::encode_u32(ref), id_key(p.victim));
        if (!s.ok() && s.code() != Status::Code::kAlreadyExists) return s;
      }
      return Status::OK();
    });
    p.expect_problem("far");  // the stored sets fail to load: "index: Corruption: far: bad entry"
    // ...after the row checks, which still run: the row deleted is named.
    p.expect_problem("refdist/" + std::to_string(p.victim) + ": clip missing from the index");
  }
  SUBCASE("an index row whose stored reference distance changed") {
    Planted p;
    std::size_t damaged = 0;
    p.edit([&](storage::WriteTxn& w, const db::Tables& t) -> Status {
      auto bytes = w.get(t.refdist, id_key(p.victim));
      if (!bytes.ok()) return bytes.status();
      std::uint32_t version = 0;
      index::ClipRow row;
      MOCAPDB_RETURN_IF_ERROR(db::decode_refrow(*bytes, 0, "refdist", &version, row));
      // The first reference at a non-zero distance (0 * 1.5 would be no change:
      // the victim may be a reference, or as near as makes no difference).
      while (damaged < row.ref_dist.size() && !(row.ref_dist[damaged] > 1e-3f)) ++damaged;
      if (damaged == row.ref_dist.size()) return Status::FailedPrecondition("no reference at a non-zero distance");
      row.ref_dist[damaged] *= 1.5f;
      return w.put(t.refdist, id_key(p.victim), db::encode_refrow(version, row));
    });
    p.expect_problem("refdist/" + std::to_string(p.victim) + ": distance to reference " + std::to_string(damaged));
  }
  SUBCASE("a clip record whose joint count or frame rate disagrees with its motion") {
    Planted p;
    edit_clip(p, [](ClipInfo& c) {
      c.joints += 1;
      return Status::OK();
    });
    p.expect_problem("motion/" + std::to_string(p.victim) + ": joint count disagrees");
  }
  SUBCASE("a clip record whose joint map does not fit its motion") {
    Planted p;
    edit_clip(p, [](ClipInfo& c) {
      if (c.joint_map.size() != 16) return Status::FailedPrecondition("no joint map stored");
      std::swap(c.joint_map[0], c.joint_map[15]);  // root <-> right ankle: the ankle is no descendant of the root
      return Status::OK();
    });
    p.expect_problem("clips/" + std::to_string(p.victim) + ": the stored joint map does not fit its motion");
    {
      auto db = open_db(p.file);
      auto joints = db->mapped_joints(p.victim);
      CHECK(joints.status().IsCorruption());
      CHECK_MESSAGE(joints.status().ToString().find("joint map does not fit its motion: chest joint") != std::string::npos,
                    joints.status().ToString());
    }
    // show still shows the clip, with the reason its joints are not.
    REQUIRE_MESSAGE(std::filesystem::exists(cli_binary()), "the CLI is built with the tests, expected at " << cli_binary().string());
    std::string out;
    CHECK(run_cli(p.dir.path(), {"show", p.file.string(), std::to_string(p.victim), "--json"}, out) == 0);
    CHECK(out.find("\"mapped_joints_error\":\"Corruption: clips/" + std::to_string(p.victim)) != std::string::npos);
    CHECK(out.find("\"mapped_joints\":") == std::string::npos);
  }
  for (bool current : {true, false}) {
    // verify decodes the current model once for the embeddings' width and
    // reuses that status; an older (kept) model is decoded in the models check.
    SUBCASE(current ? "a damaged current model record, named once" : "a damaged older model record, named once") {
      Planted p;
      {
        auto db = open_db(p.file);
        BuildOptions b = small_build();
        b.sample_frames = 100;
        b.retrain = true;  // model 2 becomes current, model 1 stays stored
        auto built = db->build(b);
        REQUIRE_MESSAGE(built.ok(), built.status().ToString());
      }
      std::uint32_t version = 0;
      p.edit([&](storage::WriteTxn& w, const db::Tables& t) -> Status {
        auto st = w.get(t.meta, db::kMetaState);
        if (!st.ok()) return st.status();
        auto state = db::decode_state(*st);
        if (!state.ok()) return state.status();
        if (state->model_version != 2) return Status::FailedPrecondition("expected model 2, got " + std::to_string(state->model_version));
        version = current ? state->model_version : state->model_version - 1;
        auto bytes = w.get(t.models, storage::encode_u32(version));
        if (!bytes.ok()) return bytes.status();
        const std::string half(bytes->substr(0, bytes->size() / 2));  // a view is only valid until the next put
        return w.put(t.models, storage::encode_u32(version), half);
      });
      auto db = open_db(p.file);
      auto v = db->verify();
      REQUIRE(v.ok());
      int named = 0;
      for (const auto& problem : v->problems) named += problem.find("models/" + std::to_string(version)) != std::string::npos;
      CHECK_MESSAGE(named == 1, first_problem(*v) << " / " << v->problems.size());
    }
  }
  SUBCASE("a models key that is not a 4-byte version") {
    Planted p;
    p.edit([&](storage::WriteTxn& w, const db::Tables& t) { return w.put(t.models, std::string(5, '\x01'), "x"); });
    p.expect_problem("models: a key of 5 bytes");
  }
  SUBCASE("an embedding narrower than the model's frames (e.g. written by a build that dropped a part)") {
    Planted p;
    std::uint32_t narrow_dims = 0;
    p.edit([&](storage::WriteTxn& w, const db::Tables& t) -> Status {
      auto bytes = w.get(t.embeddings, id_key(p.victim));
      if (!bytes.ok()) return bytes.status();
      auto e = db::decode_embedding(*bytes, "embeddings");
      if (!e.ok()) return e.status();
      db::FramesRec narrow = *e;
      narrow.dims = e->dims - 1;
      narrow.values.clear();
      for (std::uint32_t f = 0; f < e->frames; ++f)
        for (std::uint32_t d = 0; d < narrow.dims; ++d) narrow.values.push_back(e->values[std::size_t{f} * e->dims + d]);
      narrow_dims = narrow.dims;
      return w.put(t.embeddings, id_key(p.victim), db::encode_embedding(narrow));
    });
    p.expect_problem("embeddings/" + std::to_string(p.victim) + ": " + std::to_string(narrow_dims) +
                     " values per frame");
  }
}

TEST_CASE("crash: a file of a newer format is refused, writable or read-only, and left as it was") {
  Planted p;
  p.edit([&](storage::WriteTxn& w, const db::Tables& t) {
    return w.put(t.meta, db::kMetaFormat, db::encode_format(db::kFormatVersion + 1));
  });
  const auto before = read_file(p.file);
  for (bool read_only : {false, true}) {
    Options o;
    o.read_only = read_only;
    o.no_sync = true;
    auto db = Database::open(p.file, o);
    REQUIRE_FALSE(db.ok());
    CHECK(db.status().code() == Status::Code::kNotSupported);
    CHECK_MESSAGE(db.status().ToString().find("database format " + std::to_string(db::kFormatVersion + 1)) !=
                      std::string::npos,
                  db.status().ToString());
  }
  CHECK(read_file(p.file) == before);
}

namespace {

// The stored bytes of every value of the record tables, seal included.
std::map<std::pair<std::string, std::string>, std::string> stored_values(const std::filesystem::path& file) {
  auto env = storage::Environment::open(file, storage::EnvOptions{});
  REQUIRE(env.ok());
  auto t = db::Tables::open(**env);
  REQUIRE(t.ok());
  auto txn = (*env)->begin_read();
  REQUIRE(txn.ok());
  std::map<std::pair<std::string, std::string>, std::string> out;
  for (const auto& [name, table] : t->all()) {
    if (table.seal() == storage::SealMode::kNone) continue;  // the sets
    auto c = txn->cursor(table.with_seal(storage::SealMode::kNone));
    for (bool ok = c.first(); ok; ok = c.next()) out[{std::string(name), std::string(c.key())}] = std::string(c.value());
  }
  return out;
}

// What an older build wrote: every record without a seal, format 1.
void make_format1(Planted& p) {
  p.edit([&](storage::WriteTxn& w, const db::Tables& t) {
    for (const auto& [name, table] : t.all()) {
      if (table.seal() == storage::SealMode::kNone) continue;
      auto raw = table.with_seal(storage::SealMode::kNone);
      std::vector<std::pair<std::string, std::string>> rows;
      auto c = w.cursor(table);
      for (bool ok = c.first(); ok; ok = c.next()) rows.emplace_back(c.key(), c.value());
      MOCAPDB_RETURN_IF_ERROR(c.status());
      for (const auto& [k, v] : rows)
        MOCAPDB_RETURN_IF_ERROR(w.put(raw, k, k == db::kMetaFormat && name == db::table::kMeta
                                                  ? db::encode_format(1) : v));
    }
    return Status::OK();
  });
}

std::size_t count_sealed(const std::filesystem::path& file) {
  std::size_t n = 0;
  for (const auto& [where, bytes] : stored_values(file))
    n += storage::unseal(where.second, bytes, storage::SealMode::kRequire, where.first).ok();
  return n;
}

std::string knn_ids(Database& db, ClipId id, const char* mode) {
  QueryInput q;
  q.id = id;
  QueryParams p;
  p.mode = mode;
  auto r = db.knn(q, 5, p);
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  std::string s;
  for (const auto& h : r->hits) s += std::to_string(h.id) + " ";
  return s;
}

}  // namespace

TEST_CASE("crash: every record of a new file is sealed; a record without its seal or under another key is refused") {
  Planted p;
  const auto values = stored_values(p.file);
  REQUIRE(values.size() > 20);
  for (const auto& [where, bytes] : values) {
    auto u = storage::unseal(where.second, bytes, storage::SealMode::kRequire, where.first);
    CHECK_MESSAGE(u.ok(), u.status().ToString());
  }
  const std::string victim = storage::encode_u64(p.victim);
  SUBCASE("a clip record without its seal") {
    p.edit([&](storage::WriteTxn& w, const db::Tables& t) {
      auto rec = w.get(t.clips, victim);
      MOCAPDB_RETURN_IF_ERROR(rec.status());
      const std::string payload(*rec);
      return w.put(t.clips.with_seal(storage::SealMode::kNone), victim, payload);
    });
    {
      auto db = open_db(p.file);
      auto listed = db->clips();
      REQUIRE_FALSE(listed.ok());
      CHECK(listed.status().IsCorruption());
    }
    p.expect_problem("clips/" + std::to_string(p.victim) + ": value of");
  }
  SUBCASE("an embedding moved under another clip's key") {
    ClipId other = 0;
    p.edit([&](storage::WriteTxn& w, const db::Tables& t) {
      auto raw = t.embeddings.with_seal(storage::SealMode::kNone);
      auto c = w.cursor(raw);
      for (bool ok = c.first(); ok && other == 0; ok = c.next())
        if (*storage::decode_u64(c.key()) != p.victim) other = *storage::decode_u64(c.key());
      REQUIRE(other != 0);
      auto mine = w.get(raw, victim);
      MOCAPDB_RETURN_IF_ERROR(mine.status());
      const std::string sealed_bytes(*mine);
      return w.put(raw, storage::encode_u64(other), sealed_bytes);  // a valid seal, for the victim's key
    });
    {
      auto db = open_db(p.file);
      QueryInput q;
      q.id = p.victim;
      auto r = db->knn(q, 3, QueryParams{});
      REQUIRE_FALSE(r.ok());
      CHECK(r.status().IsCorruption());
    }
    p.expect_problem("embeddings/" + std::to_string(other) + ": value fails its seal");
  }
}

TEST_CASE("crash: a format-1 file (records without seals) reads as before; this build writes it as older builds do") {
  Planted p;
  std::string before_exact, before_index;
  {
    auto db = open_db(p.file);
    before_exact = knn_ids(*db, p.victim, "exact");
    before_index = knn_ids(*db, p.victim, "auto");
  }
  make_format1(p);
  for (const auto& [where, bytes] : stored_values(p.file))
    REQUIRE_FALSE(storage::unseal(where.second, bytes, storage::SealMode::kRequire, where.first).ok());
  {
    auto db = open_db(p.file);
    auto v = db->verify();
    REQUIRE(v.ok());
    CHECK_MESSAGE(v->ok(), first_problem(*v));
    CHECK(knn_ids(*db, p.victim, "exact") == before_exact);
    CHECK(knn_ids(*db, p.victim, "auto") == before_index);
    REQUIRE(db->write([&](WriteBatch& b) { return b.set_tag(p.victim, "kind", "resealed"); }).ok());
  }
  // Nothing sealed: every value is what an older build reads (raw u64
  // clip ids in `checksums`, records its decoders take as they are).
  const auto older_build_reads = [&](std::uint32_t format) {
    const auto after = stored_values(p.file);
    CHECK(count_sealed(p.file) == 0);
    for (const auto& [where, bytes] : after)
      if (where.first == db::table::kChecksums) CHECK(storage::decode_u64(bytes).ok());
    CHECK(db::decode_clip(after.at({"clips", storage::encode_u64(p.victim)}), "clips").ok());
    CHECK(db::decode_state(after.at({"meta", std::string(db::kMetaState)})).ok());
    CHECK(*db::decode_format(after.at({"meta", std::string(db::kMetaFormat)})) == format);
  };
  older_build_reads(1);
  auto db = open_db(p.file);
  auto v = db->verify();
  REQUIRE(v.ok());
  CHECK_MESSAGE(v->ok(), first_problem(*v));
  auto info = db->clip(p.victim);
  REQUIRE(info.ok());
  CHECK(info->tags.at("kind") == "resealed");
  // A speed-normalised model (the default) needs format 4, which implies
  // seals: refused on this file, which stays as it was.
  {
    BuildOptions normalized = small_build();
    normalized.sample_frames = 100;
    normalized.retrain = true;
    auto refused = db->build(normalized);
    CHECK(refused.status().code() == Status::Code::kFailedPrecondition);
    CHECK(refused.status().ToString().find("mocapdb upgrade") != std::string::npos);
    // DTW's ERP term alone (also a default) needs format 5: refused too, and named.
    BuildOptions erp_only = normalized;
    erp_only.speed_normalize = false;
    erp_only.yaw_smoothing = 0;
    auto erp_refused = db->build(erp_only);
    CHECK(erp_refused.status().code() == Status::Code::kFailedPrecondition);
    CHECK(erp_refused.status().ToString().find("format 5") != std::string::npos);
    CHECK(erp_refused.status().ToString().find("--erp-weight 0") != std::string::npos);
    CHECK(erp_refused.status().ToString().find("--speed-normalize") == std::string::npos);
    CHECK(erp_refused.status().ToString().find("--yaw-smoothing") == std::string::npos);
    // Yaw smoothing alone (a default too) needs format 6.
    BuildOptions yaw_only = erp_only;
    yaw_only.erp_weight = 0;
    yaw_only.yaw_smoothing = 1;
    auto yaw_refused = db->build(yaw_only);
    CHECK(yaw_refused.status().code() == Status::Code::kFailedPrecondition);
    CHECK(yaw_refused.status().ToString().find("format 6") != std::string::npos);
    CHECK(yaw_refused.status().ToString().find("--yaw-smoothing 0") != std::string::npos);
    CHECK(yaw_refused.status().ToString().find("--erp-weight") == std::string::npos);
    // All three: every flag named, the newest mark.
    const std::string all = refused.status().ToString();
    CHECK(all.find("format 6") != std::string::npos);
    for (const char* flag : {"--speed-normalize false", "--erp-weight 0", "--yaw-smoothing 0"})
      CHECK_MESSAGE(all.find(flag) != std::string::npos, flag);
    db.reset();
    older_build_reads(1);
    db = open_db(p.file);
  }
  // A discriminant model still marks such a file format 2 (format-1 builds
  // must refuse it); a new file is 3 already and stays 3 (database_test).
  auto clips = db->clips();
  REQUIRE(clips.ok());
  REQUIRE(db->write([&](WriteBatch& b) {
               for (const ClipInfo& c : *clips) MOCAPDB_RETURN_IF_ERROR(b.set_tag(c.id, "content", c.id % 2 ? "a" : "b"));
               return Status::OK();
             }).ok());
  BuildOptions o = small_build();
  o.sample_frames = 100;
  o.retrain = true;
  o.discriminant_tag = "content";
  o.speed_normalize = false;
  o.erp_weight = 0;  // any of these would mark the file 4, 5 or 6 (sealed only: refused here)
  o.yaw_smoothing = 0;
  auto built = db->build(o);
  REQUIRE_MESSAGE(built.ok(), built.status().ToString());
  CHECK(built->discriminant_dims == 1);
  db.reset();
  older_build_reads(2);
}

TEST_CASE("crash: upgrade seals a format-1 file in batches; a failure midway leaves it readable, a rerun finishes") {
  Planted p;
  make_format1(p);
  const std::size_t records = stored_values(p.file).size();
  REQUIRE(count_sealed(p.file) == 0);
  std::string before_exact, before_index;
  {
    auto db = open_db(p.file);
    before_exact = knn_ids(*db, p.victim, "exact");
    before_index = knn_ids(*db, p.victim, "auto");
    auto v = db->verify();
    REQUIRE(v.ok());
    CHECK(v->ok());
    CHECK(v->format == 1);
    CHECK(v->unsealed_records == records);
    CHECK(db->stats()->format == 1);
  }
  UpgradeOptions small;
  small.batch_bytes = 1;  // one record per transaction
  {
    // The 5th commit fails: four records sealed, the file still format 1.
    ::setenv("MOCAPDB_FAULT", "commit_fail_after=4", 1);
    auto db = open_db(p.file);
    ::unsetenv("MOCAPDB_FAULT");
    auto failed = db->upgrade(small);
    REQUIRE_FALSE(failed.ok());
    CHECK(failed.status().ToString().find("injected commit failure") != std::string::npos);
  }
  CHECK(count_sealed(p.file) == 4);
  // Still what an older build reads: `checksums` (raw u64 ids) is sealed
  // only with the format, in the last transaction.
  for (const auto& [where, bytes] : stored_values(p.file))
    if (where.first == db::table::kChecksums) CHECK(storage::decode_u64(bytes).ok());
  {
    auto db = open_db(p.file);
    auto v = db->verify();
    REQUIRE(v.ok());
    CHECK_MESSAGE(v->ok(), first_problem(*v));
    CHECK(v->format == 1);
    CHECK(v->unsealed_records == records - 4);
    CHECK(knn_ids(*db, p.victim, "exact") == before_exact);
    auto done = db->upgrade(small);
    REQUIRE_MESSAGE(done.ok(), done.status().ToString());
    CHECK(done->format_before == 1);
    CHECK(done->format_after == 3);
    CHECK(done->records_sealed == records - 4);
    CHECK(done->records_checked == records);
    const std::size_t checksums = db->clips()->size();  // one per clip
    // One record per batch, then the marking transaction, which seals `checksums`.
    CHECK(done->transactions >= records - 4 - checksums + 1);
  }
  CHECK(count_sealed(p.file) == records);
  auto db = open_db(p.file);  // format 3 now: values without a seal are refused
  auto v = db->verify();
  REQUIRE(v.ok());
  CHECK_MESSAGE(v->ok(), first_problem(*v));
  CHECK(v->format == 3);
  CHECK(v->unsealed_records == 0);
  CHECK(db->stats()->format == 3);
  CHECK(knn_ids(*db, p.victim, "exact") == before_exact);
  CHECK(knn_ids(*db, p.victim, "auto") == before_index);
  // This handle's writes are sealed from now on; the file reopens clean.
  REQUIRE(db->write([&](WriteBatch& b) { return b.set_tag(p.victim, "after", "upgrade"); }).ok());
  db.reset();
  db = open_db(p.file);
  v = db->verify();
  REQUIRE(v.ok());
  CHECK_MESSAGE(v->ok(), first_problem(*v));
  CHECK(v->unsealed_records == 0);
  auto again = db->upgrade(UpgradeOptions{});  // format 3: only checked
  REQUIRE(again.ok());
  CHECK(again->records_sealed == 0);
  CHECK(again->records_checked == records);
  CHECK(again->transactions == 0);
  CHECK(again->format_before == 3);
}

TEST_CASE("crash: upgrade through a full map, of a damaged old file, and of a format-3 file with an unsealed value") {
  SUBCASE("a full map in a batch: write() reruns it, nothing counted twice") {
    Planted p;
    make_format1(p);
    const std::size_t records = stored_values(p.file).size();
    ::setenv("MOCAPDB_FAULT", "map_full_at_put=3", 1);
    auto db = open_db(p.file);
    ::unsetenv("MOCAPDB_FAULT");
    auto r = db->upgrade(UpgradeOptions{});
    REQUIRE_MESSAGE(r.ok(), r.status().ToString());
    CHECK(r->records_sealed == records);
    CHECK(r->records_checked == records);
    db.reset();
    CHECK(count_sealed(p.file) == records);
  }
  SUBCASE("an old file verify finds damaged is refused and left as it was") {
    Planted p;
    make_format1(p);
    p.edit([&](storage::WriteTxn& w, const db::Tables& t) { return w.del(t.features, storage::encode_u64(p.victim)); });
    const auto before = stored_values(p.file);
    auto db = open_db(p.file);
    auto r = db->upgrade(UpgradeOptions{});
    REQUIRE_FALSE(r.ok());
    CHECK(r.status().code() == Status::Code::kFailedPrecondition);
    CHECK(r.status().ToString().find("features/" + std::to_string(p.victim) + ": missing") != std::string::npos);
    db.reset();
    CHECK(stored_values(p.file) == before);
  }
  SUBCASE("a format-3 file: a value without its seal is reported, not sealed") {
    Planted p;
    const std::string victim = storage::encode_u64(p.victim);
    p.edit([&](storage::WriteTxn& w, const db::Tables& t) {
      auto rec = w.get(t.clips, victim);
      MOCAPDB_RETURN_IF_ERROR(rec.status());
      const std::string payload(*rec);
      return w.put(t.clips.with_seal(storage::SealMode::kNone), victim, payload);
    });
    const auto before = stored_values(p.file);
    auto db = open_db(p.file);
    auto r = db->upgrade(UpgradeOptions{});
    REQUIRE_FALSE(r.ok());
    CHECK(r.status().IsCorruption());
    CHECK(r.status().ToString().find("clips/" + std::to_string(p.victim)) != std::string::npos);
    db.reset();
    CHECK(stored_values(p.file) == before);
  }
}

TEST_CASE("crash: a Database that had a format-1 file open while another process upgraded it seals its next write") {
  const auto cli = cli_binary();
  REQUIRE_MESSAGE(std::filesystem::exists(cli), "the CLI is built with the tests, expected at " << cli.string());
  Planted p;
  make_format1(p);
  auto db = open_db(p.file);
  REQUIRE(db->stats()->format == 1);
  std::string out;
  REQUIRE(run_cli(p.dir.path(), {"upgrade", "--json", p.file.string()}, out) == 0);
  CHECK(out.find("\"format_after\":3") != std::string::npos);
  REQUIRE(db->write([&](WriteBatch& b) { return b.set_tag(p.victim, "kind", "written after the upgrade"); }).ok());
  db.reset();
  CHECK(count_sealed(p.file) == stored_values(p.file).size());
  db = open_db(p.file);  // format 3 now: an unsealed value would not open
  auto v = db->verify();
  REQUIRE(v.ok());
  CHECK_MESSAGE(v->ok(), first_problem(*v));
  CHECK(db->clip(p.victim)->tags.at("kind") == "written after the upgrade");
}

TEST_CASE("crash: a populated file without its format record is refused, not re-initialised") {
  Planted p;
  // Without meta/state either: the records in the other tables still count.
  p.edit([&](storage::WriteTxn& w, const db::Tables& t) {
    MOCAPDB_RETURN_IF_ERROR(w.del(t.meta, db::kMetaFormat));
    return w.del(t.meta, db::kMetaState);
  });
  const auto before = read_file(p.file);
  Options o;
  o.no_sync = true;
  auto db = Database::open(p.file, o);
  REQUIRE_FALSE(db.ok());
  CHECK(db.status().IsCorruption());
  CHECK(db.status().ToString().find("meta/format missing") != std::string::npos);
  CHECK(read_file(p.file) == before);
}

TEST_CASE("crash: upgrade refuses a read-only handle; verify names a record failing its seal once") {
  {
    Planted p;
    make_format1(p);
    Options o;
    o.no_sync = true;
    o.read_only = true;
    auto ro = Database::open(p.file, o);
    REQUIRE(ro.ok());
    auto r = (*ro)->upgrade(UpgradeOptions{});
    REQUIRE_FALSE(r.ok());
    CHECK(r.status().code() == Status::Code::kFailedPrecondition);
  }
  Planted p;  // format 3; a refdist row loses its seal (the index no longer loads)
  const std::string victim = storage::encode_u64(p.victim);
  p.edit([&](storage::WriteTxn& w, const db::Tables& t) {
    auto rec = w.get(t.refdist, victim);
    MOCAPDB_RETURN_IF_ERROR(rec.status());
    const std::string payload(*rec);
    return w.put(t.refdist.with_seal(storage::SealMode::kNone), victim, payload);
  });
  auto db = open_db(p.file);
  auto v = db->verify();
  REQUIRE(v.ok());
  const std::string name = "refdist/" + std::to_string(p.victim) + ": value of";
  int mentions = 0;
  for (const auto& problem : v->problems) mentions += problem.find(name) != std::string::npos;
  CHECK_MESSAGE(mentions == 1, first_problem(*v));
}
