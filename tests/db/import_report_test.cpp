// What import, build and eval report when they stop early: a cancel flag
// (ImportOptions / BuildOptions / EvalOptions::cancel), a failed later
// batch (ImportReport through `partial`), and the manifest's coverage and
// options that had no effect.
#include <doctest/doctest.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <set>
#include <thread>

#include "db_test_util.h"
#include "mocapdb/database.h"
#include "test_support.h"

using namespace mocapdb;
using namespace mocapdb::dbtest;
using mocapdb::testing::TempDir;

namespace {

std::vector<std::string> names(std::span<const std::filesystem::path> files) {
  std::vector<std::string> out;
  for (const auto& f : files) out.push_back(f.string());
  return out;
}

std::vector<std::filesystem::path> cmu_bvh_files() {
  std::vector<std::filesystem::path> out;
  for (const auto& f : cmu_files())
    if (f.extension() == ".bvh") out.push_back(f);
  return out;
}

}  // namespace

TEST_CASE("an import cancelled between batches keeps the batches written and names the files it did not write") {
  TempDir dir;
  const auto files = generate_clips(dir / "clips", 12, 21);
  auto db = open_db(dir / "db.mocapdb");
  std::atomic<bool> cancel{false};
  ImportOptions o;
  o.batch = 4;
  o.cancel = &cancel;
  ImportReport partial;
  // The progress callback runs after a batch was parsed, before it is
  // written: set during the second batch, the first batch stays written.
  auto r = db->import(files, o, [&](const ImportProgress& p) { cancel = p.done >= 8; }, &partial);
  REQUIRE_FALSE(r.ok());
  CHECK(r.status().code() == Status::Code::kCancelled);
  CHECK(r.status().message().find("the 4 clips of its earlier batches stay committed") != std::string::npos);
  CHECK(partial.inserted.size() == 4);
  CHECK(partial.not_written == names(std::span(files).subspan(4)));
  CHECK(partial.failures.empty());
  CHECK(db->clips()->size() == 4);
  CHECK(db->verify()->ok());

  // Importing the files not written finishes the job.
  cancel = false;
  std::vector<std::filesystem::path> rest(partial.not_written.begin(), partial.not_written.end());
  ImportReport second;
  auto done = db->import(rest, o, {}, &second);
  REQUIRE_MESSAGE(done.ok(), done.status().ToString());
  CHECK(done->inserted.size() == 8);
  CHECK(second.inserted == done->inserted);  // on success, partial is the report returned
  CHECK(second.not_written.empty());
  CHECK(db->clips()->size() == 12);

  // Set before the call: nothing read, nothing written, every file named.
  cancel = true;
  const auto more = generate_clips(dir / "more", 3, 22);
  ImportReport none;
  auto refused = db->import(more, o, {}, &none);
  CHECK(refused.status().code() == Status::Code::kCancelled);
  CHECK(refused.status().message() == "import cancelled");
  CHECK(none.inserted.empty());
  CHECK(none.bytes_parsed == 0);
  CHECK(none.not_written == names(more));
  ImportOptions strict = o;
  strict.strict = true;
  ImportReport strict_report;
  CHECK(db->import(more, strict, {}, &strict_report).status().code() == Status::Code::kCancelled);
  CHECK(strict_report.not_written.empty());  // strict: the import as a whole was refused, nothing to resume
  CHECK(db->clips()->size() == 12);
}

TEST_CASE("an error of a later batch returns it; `partial` names the ids committed and the files not written") {
  TempDir dir;
  const auto files = generate_clips(dir / "clips", 8, 23);
  const auto file = dir / "db.mocapdb";
  { auto db = open_db(file); }  // created: the import's commits are the only ones counted below
  ::setenv("MOCAPDB_FAULT", "commit_fail_after=1", 1);
  auto db = open_db(file);
  ::unsetenv("MOCAPDB_FAULT");
  ImportOptions o;
  o.batch = 3;
  ImportReport partial;
  auto r = db->import(files, o, {}, &partial);
  REQUIRE_FALSE(r.ok());
  CHECK(r.status().code() == Status::Code::kIOError);
  CHECK(r.status().message().find("injected commit failure") != std::string::npos);
  CHECK(r.status().message().find("after the 3 clips of its earlier batches were committed (they stay)") !=
        std::string::npos);
  CHECK(partial.inserted.size() == 3);
  // The batch whose commit failed (files 3-5) and the one after it.
  CHECK(partial.not_written == names(std::span(files).subspan(3)));
  auto stored = db->clips();
  REQUIRE(stored.ok());
  REQUIRE(stored->size() == 3);
  for (std::size_t i = 0; i < 3; ++i) CHECK(stored->at(i).id == partial.inserted[i]);
}

TEST_CASE("import reports files without a manifest row, manifest rows naming no file, and an ASF with no .amc") {
  TempDir dir;
  auto db = open_db(dir / "db.mocapdb");
  const auto bvh = cmu_bvh_files();
  REQUIRE(bvh.size() >= 2);
  const auto manifest = dir / "tags.csv";
  write_file(manifest, "file,content\n" + bvh[0].stem().string() + ",walk\nnot_given,run\nalso/not_given.bvh,jump\n");
  ImportOptions o;
  o.tags.manifest = manifest;
  o.asf = testing::fixture("cmu/asf-amc/backflip.asf");
  auto r = db->import(bvh, o);
  REQUIRE_MESSAGE(r.ok(), r.status().ToString());
  CHECK(r->inserted.size() == bvh.size());
  CHECK(r->without_manifest_row == names(std::span(bvh).subspan(1)));
  REQUIRE(r->unused_manifest_rows.size() == 2);
  CHECK(r->unused_manifest_rows[0] == manifest.string() + ":3: not_given");
  CHECK(r->unused_manifest_rows[1] == manifest.string() + ":4: also/not_given.bvh");
  REQUIRE(r->warnings.size() == 1);
  CHECK(r->warnings[0].find("backflip.asf unused: no .amc file") != std::string::npos);
  CHECK(db->clip(r->inserted[0])->tags.at("content") == "walk");

  // Every row used, no manifest, no ASF: nothing to report.
  auto again = db->import(std::span(bvh).first(1), ImportOptions{});
  REQUIRE(again.ok());
  CHECK(again->without_manifest_row.empty());
  CHECK(again->unused_manifest_rows.empty());
  CHECK(again->warnings.empty());

  // A missing ASF is refused once, before any file is read.
  ImportOptions missing;
  missing.asf = dir / "no.asf";
  auto refused = db->import(cmu_files(), missing);
  REQUIRE_FALSE(refused.ok());
  CHECK(refused.status().IsNotFound());
  CHECK(refused.status().message() == "ASF " + (dir / "no.asf").string() + ": no such file");
}

TEST_CASE("a cancelled build or eval leaves the database as it was; a cancel at any moment of a build keeps that") {
  TempDir dir;
  const auto file = dir / "db.mocapdb";
  auto db = open_db(file);
  ImportOptions one_class;
  one_class.tags.fixed["set"] = "generated";
  REQUIRE(db->import(generate_clips(dir / "clips", 40, 24), one_class).ok());
  REQUIRE(db->build(small_build()).ok());
  const auto before = *db->stats();
  std::atomic<bool> cancel{true};
  BuildOptions b = small_build();
  b.retrain = true;
  b.cancel = &cancel;
  auto refused = db->build(b);
  CHECK(refused.status().code() == Status::Code::kCancelled);
  CHECK(refused.status().message() == "build cancelled (the database is unchanged)");
  CHECK(db->stats()->generation == before.generation);
  EvalOptions e;
  e.tag = "set";
  e.cancel = &cancel;
  CHECK(db->evaluate(e).status().code() == Status::Code::kCancelled);

  // A cancel from another thread lands in whatever stage runs (training,
  // embedding, the index's distances, its slack, the write): the build
  // either lands whole or changes nothing.
  std::size_t cancelled = 0, landed = 0;
  for (int delay_us : {0, 200, 1000, 3000, 10000, 30000, 100000}) {
    cancel = false;
    const auto gen = db->stats()->generation;
    const auto model = db->stats()->model_version;
    std::thread canceller([&] {
      std::this_thread::sleep_for(std::chrono::microseconds(delay_us));
      cancel = true;
    });
    auto r = db->build(b);
    canceller.join();
    if (r.ok()) {
      ++landed;
      CHECK(db->stats()->model_version == model + 1);
    } else {
      REQUIRE_MESSAGE(r.status().code() == Status::Code::kCancelled, r.status().ToString());
      ++cancelled;
      CHECK(db->stats()->generation == gen);
      CHECK(db->stats()->model_version == model);
    }
    auto v = db->verify();
    REQUIRE(v.ok());
    CHECK(v->ok());
  }
  CHECK(cancelled >= 1);
  MESSAGE("builds cancelled " << cancelled << ", landed " << landed);
}
