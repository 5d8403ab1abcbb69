// Engine-level concurrency: reader threads (and a reader process) query
// while a writer imports, removes and rebuilds on a map that has to grow.
// Each read call must see one consistent snapshot; readers never stall the
// writer; committed clips are found afterwards; a reader process that died
// holding a snapshot leaves no stale slot once the database is opened.
// Run under ThreadSanitizer in CI (build-tsan, -DMOCAPDB_TSAN=ON).
#include <doctest/doctest.h>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <map>
#include <mutex>
#include <set>
#include <thread>

#include "db_test_util.h"
#include "storage/env.h"

using namespace mocapdb;
using namespace mocapdb::dbtest;
using mocapdb::testing::TempDir;

namespace {

using Clock = std::chrono::steady_clock;

// Every clip carries origin=<...>: within one snapshot the tag counts must
// add up to the clip count.
std::uint64_t tagged(const DatabaseStats& s) {
  std::uint64_t n = 0;
  auto it = s.tag_counts.find("origin");
  if (it != s.tag_counts.end())
    for (const auto& [v, c] : it->second) n += c;
  return n;
}

ImportOptions tagged_import() {
  ImportOptions io;
  io.jobs = 1;
  io.tags.fixed["origin"] = "generated";
  return io;
}

std::filesystem::path make_database(const TempDir& dir, const std::vector<std::filesystem::path>& base) {
  auto file = dir / "db.mocapdb";
  Options o;
  o.no_sync = true;
  o.threads = 1;
  o.initial_map_size = 1 << 20;  // the writer's imports must grow the map under the readers
  auto db = Database::open(file, o);
  REQUIRE(db.ok());
  auto rep = (*db)->import(base, tagged_import());
  REQUIRE_MESSAGE(rep.ok(), rep.status().ToString());
  REQUIRE((*db)->build(small_build(60)).ok());
  return file;
}

// What the writer committed, for the readers' checks afterwards.
struct Committed {
  std::mutex mu;
  std::set<std::uint64_t> counts;        // clip count after each commit (and at the start)
  std::atomic<std::uint64_t> generation{0};  // highest generation known committed
  std::atomic<int> commits_during_reads{0};
};

struct ReaderLog {
  std::vector<std::uint64_t> counts;     // clip counts observed by single calls
  std::vector<std::string> errors;
  std::size_t calls = 0;
};

void reader_loop(const Database& db, const std::atomic<bool>& stop, std::atomic<int>& in_call, Committed& committed,
                 int which, ReaderLog& log) {
  QueryParams exact;
  exact.mode = "exact";
  for (std::size_t i = 0; !stop.load(); ++i) {
    const std::uint64_t gen_before = committed.generation.load();
    ++in_call;
    auto st = db.stats();
    auto clips = db.clips({{"origin", "generated"}});
    QueryInput q;
    q.file = testing::fixture("cmu/bvh/131_01.bvh");
    auto hits = db.knn(q, 3, (i + static_cast<std::size_t>(which)) % 2 ? exact : QueryParams{});
    // A tag filter: the readers of one snapshot race to build its postings
    // (SearchState::tag_mask); it keeps every clip, so auto may use the index.
    QueryParams filtered = i % 3 == 0 ? exact : QueryParams{};
    if (i % 2) filtered.tag_filter = {{"origin", "generated"}};
    else filtered.tag_exclude = {{"origin", "none"}};
    auto kept = db.knn(q, 3, filtered);
    --in_call;
    ++log.calls;
    if (!st.ok() || !clips.ok() || !hits.ok() || !kept.ok()) {
      log.errors.push_back(!st.ok()      ? st.status().ToString()
                           : !clips.ok() ? clips.status().ToString()
                           : !hits.ok()  ? hits.status().ToString()
                                         : kept.status().ToString());
      continue;
    }
    for (const Hit& h : kept->hits)
      if (!h.tags.count("origin") || h.tags.at("origin") != "generated")
        log.errors.push_back("filtered query: hit " + std::to_string(h.id) + " lacks origin=generated");
    if (kept->hits.empty()) log.errors.push_back("filtered query: no hits");
    if (tagged(*st) != st->clips)
      log.errors.push_back("stats: " + std::to_string(st->clips) + " clips but tag counts add to " +
                           std::to_string(tagged(*st)));
    if (st->generation < gen_before)
      log.errors.push_back("stats: generation " + std::to_string(st->generation) + " older than committed " +
                           std::to_string(gen_before));
    log.counts.push_back(st->clips);
    log.counts.push_back(clips->size());
    log.counts.push_back(hits->stats.clips);
  }
}

void writer_run(Database& db, const std::vector<std::filesystem::path>& files, const std::atomic<int>& in_call,
                Committed& committed) {
  auto record = [&] {
    auto st = db.stats();
    REQUIRE(st.ok());
    std::lock_guard<std::mutex> lock(committed.mu);
    committed.counts.insert(st->clips);
    committed.generation.store(st->generation);
  };
  std::size_t next = 0;
  for (int step = 0; next < files.size(); ++step) {
    const bool reading = in_call.load() > 0;
    if (step == 4 || step == 9) {
      BuildOptions b = small_build(60);
      b.retrain = step == 4;
      b.reindex = true;
      auto built = db.build(b);
      REQUIRE_MESSAGE(built.ok(), built.status().ToString());
    } else if (step % 5 == 2) {
      auto listed = db.clips({{"origin", "generated"}});
      REQUIRE(listed.ok());
      REQUIRE(db.remove(listed->back().id).ok());
    } else {
      std::vector<std::filesystem::path> batch(files.begin() + static_cast<long>(next),
                                               files.begin() + static_cast<long>(std::min(files.size(), next + 3)));
      next += batch.size();
      auto rep = db.import(batch, tagged_import());
      REQUIRE_MESSAGE(rep.ok(), rep.status().ToString());
      REQUIRE(rep->failures.empty());
    }
    if (reading && in_call.load() > 0) ++committed.commits_during_reads;
    record();
  }
}

}  // namespace

TEST_CASE("concurrency: reader threads see consistent snapshots while a writer imports, removes and rebuilds") {
  TempDir dir;
  auto base = generate_clips(dir / "base", 12, 21);
  auto more = generate_clips(dir / "more", 24, 22);
  auto file = make_database(dir, base);
  Options o;
  o.no_sync = true;
  o.threads = 1;
  o.initial_map_size = 1 << 20;  // keep the small map: the writer grows it under the readers
  auto opened = Database::open(file, o);
  REQUIRE(opened.ok());
  Database& db = **opened;
  Committed committed;
  {
    auto st = db.stats();
    REQUIRE(st.ok());
    committed.counts.insert(st->clips);
    committed.generation = st->generation;
  }
  std::atomic<bool> stop{false};
  std::atomic<int> in_call{0};
  constexpr int kReaders = 3;
  std::vector<ReaderLog> logs(kReaders);
  std::vector<std::thread> readers;
  const auto t0 = Clock::now();
  for (int r = 0; r < kReaders; ++r)
    readers.emplace_back([&, r] { reader_loop(db, stop, in_call, committed, r, logs[static_cast<std::size_t>(r)]); });
  writer_run(db, more, in_call, committed);
  const double writer_seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  stop = true;
  for (auto& t : readers) t.join();

  std::size_t calls = 0;
  for (const auto& log : logs) {
    calls += log.calls;
    for (const auto& e : log.errors) FAIL_CHECK(e);
    for (auto c : log.counts) CHECK_MESSAGE(committed.counts.count(c), "a reader saw " << c << " clips, never committed");
  }
  auto grown = db.stats();
  REQUIRE(grown.ok());
  CHECK(grown->map_bytes > (1u << 20));
  MESSAGE("concurrency: map grew to " << grown->map_bytes << " bytes; writer " << writer_seconds << " s beside " << kReaders << " readers (" << calls
                                 << " read calls); " << committed.commits_during_reads.load()
                                 << " commits completed while a read call was running");
  CHECK(calls > 0);
  CHECK(committed.commits_during_reads.load() > 0);
  // After the writer committed, its clips are found.
  auto v = db.verify();
  REQUIRE(v.ok());
  CHECK_MESSAGE(v->ok(), first_problem(*v));
  QueryInput q;
  q.file = more.front();
  QueryParams exact;
  exact.mode = "exact";
  auto hit = db.knn(q, 1, exact);
  REQUIRE_MESSAGE(hit.ok(), hit.status().ToString());
  REQUIRE(hit->hits.size() == 1);
  CHECK(hit->hits[0].name == more.front().stem().string());
  CHECK(hit->hits[0].distance < 1e-3);
}

TEST_CASE("concurrency: a build lands although tags were written while it ran, and keeps them") {
  TempDir dir;
  auto file = make_database(dir, generate_clips(dir / "base", 12, 31));
  Options o;
  o.no_sync = true;
  o.threads = 1;
  auto opened = Database::open(file, o);
  REQUIRE(opened.ok());
  Database& db = **opened;
  auto clips = db.clips();
  REQUIRE(clips.ok());
  const ClipId id = clips->front().id;
  std::atomic<bool> building{true};
  std::atomic<int> during{0};
  std::string last;
  std::thread tagger([&] {
    for (int i = 0; building; ++i) {
      const std::string value = std::to_string(i);
      if (db.write([&](WriteBatch& b) { return b.set_tag(id, "pass", value); }).ok()) {
        last = value;
        if (building) ++during;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(2));  // the build's commit is never starved
    }
  });
  BuildOptions b = small_build(60);
  b.retrain = true;  // a build of some length: trains, embeds and indexes again
  auto built = db.build(b);
  building = false;
  tagger.join();
  REQUIRE_MESSAGE(built.ok(), built.status().ToString());  // before: Aborted, "the database changed while building"
  CHECK(built->model_version == 2);
  MESSAGE("tag commits while the build ran: " << during.load());
  CHECK(during.load() > 0);
  auto clip = db.clip(id);
  REQUIRE(clip.ok());
  CHECK(clip->tags.at("pass") == last);  // the build rewrote no clip record
  auto v = db.verify();
  REQUIRE(v.ok());
  CHECK_MESSAGE(v->ok(), first_problem(*v));
}

TEST_CASE("concurrency: a build starts again from a new snapshot when clips land while it runs, 3 times at most") {
  TempDir dir;
  auto file = make_database(dir, generate_clips(dir / "base", 12, 33));
  const auto pool = generate_clips(dir / "pool", 120, 34);
  auto opened = open_db(file);
  Database& db = *opened;
  BuildOptions b = small_build(60);
  b.retrain = true;
  std::size_t next = 0, retried = 0, exhausted = 0;
  // Imports `pool` clips one at a time while the build runs (pause_ms
  // between them; the last import may land after the build returned).
  const auto build_during_imports = [&](int pause_ms, std::size_t at_most) {
    std::atomic<bool> building{true};
    std::thread importer([&] {
      for (std::size_t n = 0; building && n < at_most && next < pool.size(); ++n) {
        std::this_thread::sleep_for(std::chrono::milliseconds(pause_ms));
        auto r = db.import(std::span(pool).subspan(next++, 1), tagged_import());
        CHECK_MESSAGE(r.ok(), r.status().ToString());  // CHECK: a REQUIRE would throw on this thread
      }
    });
    auto built = db.build(b);
    building = false;
    importer.join();
    return built;
  };
  // One clip lands early in the build: it lands then, built from the
  // snapshot holding that clip (started again if it had read the one before).
  for (int round = 0; round < 3; ++round) {
    const std::size_t before = db.stats()->clips;
    auto built = build_during_imports(1, 1);
    REQUIRE_MESSAGE(built.ok(), built.status().ToString());
    CHECK(built->attempts >= 1);
    CHECK(built->attempts <= 2);
    retried += built->attempts > 1;
    // Started again: the snapshot with the new clip. Once: with it (it
    // landed before the build read), or without it (it landed after).
    if (built->attempts > 1)
      CHECK(built->clips_embedded == before + 1);
    else
      CHECK((built->clips_embedded == before || built->clips_embedded == before + 1));
  }
  // Clips landing all the time: 3 attempts, then Aborted naming them, the
  // database as the imports left it (or, between two imports, it lands).
  for (int round = 0; round < 2; ++round) {
    auto built = build_during_imports(0, 1000);
    if (built.ok()) {
      retried += built->attempts > 1;
      continue;
    }
    CHECK(built.status().code() == Status::Code::kAborted);
    CHECK(built.status().message().find("while building (3 attempts); run build again") != std::string::npos);
    ++exhausted;
  }
  MESSAGE("builds started again " << retried << ", out of attempts " << exhausted << ", clips imported " << next);
  CHECK(retried + exhausted > 0);
  auto v = db.verify();
  REQUIRE(v.ok());
  CHECK_MESSAGE(v->ok(), first_problem(*v));
  auto last = db.build(b);  // quiet again: one attempt
  REQUIRE(last.ok());
  CHECK(last->attempts == 1);
  CHECK(last->clips_embedded == 12 + next);
}

namespace {

// A reader in another process: checks each snapshot's consistency and that
// generations never go back, until the parent closes `stop_fd`. Exit code
// 0 = clean, 1 = inconsistency, 2 = error, 3 = saw no progress.
[[noreturn]] void reader_process(const std::filesystem::path& file, int stop_fd) {
  Options o;
  o.no_sync = true;
  o.threads = 1;
  auto db = Database::open(file, o);
  if (!db.ok()) ::_exit(2);
  std::uint64_t first_gen = 0, last_gen = 0;
  for (int i = 0;; ++i) {
    auto st = (*db)->stats();
    if (!st.ok()) ::_exit(2);
    if (tagged(*st) != st->clips || st->generation < last_gen) ::_exit(1);
    if (i == 0) first_gen = st->generation;
    last_gen = st->generation;
    char c;
    if (::read(stop_fd, &c, 1) == 0) break;  // parent closed: stop
  }
  auto st = (*db)->stats();
  if (!st.ok()) ::_exit(2);
  ::_exit(st->generation > first_gen ? 0 : 3);
}

}  // namespace

TEST_CASE("concurrency: a reader process beside a writer process sees whole snapshots and the new commits") {
  TempDir dir;
  auto base = generate_clips(dir / "base", 8, 31);
  auto more = generate_clips(dir / "more", 10, 32);
  auto file = make_database(dir, base);
  int fds[2];
  REQUIRE(::pipe(fds) == 0);
  std::fflush(nullptr);
  pid_t pid = ::fork();  // before this process opens the database again
  REQUIRE(pid >= 0);
  if (pid == 0) {
    ::close(fds[1]);
    reader_process(file, fds[0]);
  }
  ::close(fds[0]);
  {
    Options o;
    o.no_sync = true;
    o.threads = 1;
    auto db = Database::open(file, o);
    REQUIRE(db.ok());
    for (const auto& f : more) {
      std::vector<std::filesystem::path> one{f};
      REQUIRE((*db)->import(one, tagged_import()).ok());
      char c = 'x';
      REQUIRE(::write(fds[1], &c, 1) == 1);  // one read per commit at least
    }
    BuildOptions b = small_build(60);
    b.reindex = true;
    REQUIRE((*db)->build(b).ok());
  }
  ::close(fds[1]);
  int status = 0;
  REQUIRE(::waitpid(pid, &status, 0) == pid);
  REQUIRE(WIFEXITED(status));
  CHECK_MESSAGE(WEXITSTATUS(status) == 0, "reader process exit code " << WEXITSTATUS(status));
}

namespace {

// Opens the raw environment, starts a read transaction, tells the parent,
// and waits to be killed: a reader slot left behind by a dead process.
[[noreturn]] void hold_snapshot(const std::filesystem::path& file, int ready_fd) {
  auto env = storage::Environment::open(file, storage::EnvOptions{});
  if (!env.ok()) ::_exit(2);
  auto txn = (*env)->begin_read();
  if (!txn.ok()) ::_exit(3);
  char c = 'r';
  if (::write(ready_fd, &c, 1) != 1) ::_exit(4);
  for (;;) ::pause();
}

void kill_a_reader_holding_a_snapshot(const std::filesystem::path& file) {
  int fds[2];
  REQUIRE(::pipe(fds) == 0);
  std::fflush(nullptr);
  pid_t pid = ::fork();
  REQUIRE(pid >= 0);
  if (pid == 0) {
    ::close(fds[0]);
    hold_snapshot(file, fds[1]);
  }
  ::close(fds[1]);
  char c;
  REQUIRE(::read(fds[0], &c, 1) == 1);
  ::close(fds[0]);
  ::kill(pid, SIGKILL);
  int status = 0;
  REQUIRE(::waitpid(pid, &status, 0) == pid);
}

// In a fresh process: how many stale slots that process's open cleared.
int stale_slots_seen_by_a_new_process(const std::filesystem::path& file) {
  int fds[2];
  REQUIRE(::pipe(fds) == 0);
  std::fflush(nullptr);
  pid_t pid = ::fork();
  REQUIRE(pid >= 0);
  if (pid == 0) {
    ::close(fds[0]);
    auto env = storage::Environment::open(file, storage::EnvOptions{});
    int n = -1;
    if (env.ok()) {
      auto st = (*env)->stats();
      if (st.ok()) n = st->stale_readers_cleared;
    }
    ::_exit(::write(fds[1], &n, sizeof n) == sizeof n ? 0 : 1);
  }
  ::close(fds[1]);
  int n = -2;
  REQUIRE(::read(fds[0], &n, sizeof n) == static_cast<ssize_t>(sizeof n));
  ::close(fds[0]);
  int status = 0;
  REQUIRE(::waitpid(pid, &status, 0) == pid);
  return n;
}

}  // namespace

// LMDB resets its reader table when the first process opens the file, so a
// stale slot matters (and is only visible) while another process keeps the
// database open: `keeper` does, holding no transaction.
pid_t start_keeper(const std::filesystem::path& file) {
  int fds[2];
  REQUIRE(::pipe(fds) == 0);
  std::fflush(nullptr);
  pid_t pid = ::fork();
  REQUIRE(pid >= 0);
  if (pid == 0) {
    ::close(fds[0]);
    auto env = storage::Environment::open(file, storage::EnvOptions{});
    char c = env.ok() ? 'k' : 'e';
    if (::write(fds[1], &c, 1) != 1) ::_exit(4);
    for (;;) ::pause();
  }
  ::close(fds[1]);
  char c = 0;
  REQUIRE(::read(fds[0], &c, 1) == 1);
  ::close(fds[0]);
  REQUIRE(c == 'k');
  return pid;
}

TEST_CASE("concurrency: a reader process killed holding a snapshot leaves no stale slot after Database::open") {
  TempDir dir;
  auto file = make_database(dir, generate_clips(dir / "base", 4, 41));
  pid_t keeper = start_keeper(file);
  // Control: the dead reader's slot is there and a new open clears it.
  kill_a_reader_holding_a_snapshot(file);
  CHECK(stale_slots_seen_by_a_new_process(file) == 1);
  // Database::open clears it itself: a process opening afterwards finds none.
  kill_a_reader_holding_a_snapshot(file);
  Options o;
  o.no_sync = true;
  auto db = Database::open(file, o);
  REQUIRE(db.ok());
  CHECK(stale_slots_seen_by_a_new_process(file) == 0);
  // And the writer is not held back by the dead snapshot.
  std::vector<std::filesystem::path> one{generate_clips(dir / "more", 1, 42).front()};
  CHECK((*db)->import(one, tagged_import()).ok());
  ::kill(keeper, SIGKILL);
  int status = 0;
  REQUIRE(::waitpid(keeper, &status, 0) == keeper);
}
