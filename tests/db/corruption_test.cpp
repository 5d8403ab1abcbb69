// Database-level corruption survey: a real database (generated clips cut
// from the CMU fixtures plus one CMU ASF/AMC clip, with a model and an
// index) is copied and damaged at seeded positions — bit flips and zeroed
// runs inside located FlatBuffer records and zstd blobs, anywhere in the
// file, and truncations. Each damaged copy is opened, verified, listed,
// exported, queried and dumped in a child process (LMDB keeps no page
// checksums and may abort on a damaged page; the child turns that into a
// counted outcome), and every answer is compared with the undamaged file's.
//
// Claims tested: salvage of every damaged copy keeps no clip that differs
// from the undamaged file (metadata, motion), writes a copy verify finds
// clean, and loses at most the one clip whose record was damaged;
// opening and reading never return a changed answer without
// verify reporting a problem (no "silent" outcome); damage inside a record
// (its FlatBuffer, a blob in it, or its seal) is always detected and named
// by key; queries on a damaged file either fail with Corruption or answer
// exactly as on the undamaged file, unless verify reports the damage.
// MOCAPDB_CORRUPTION_TRIALS=N (default 180, 60 with MOCAPDB_QUICK) and
// MOCAPDB_CORRUPTION_SEED=S (default 1) select the run.
//
// Before records were sealed (format 3, storage/seal.h) a flip in a
// FlatBuffer scalar outside the checksummed blobs -- clip metadata (fps,
// height), a refdist row's reference list -- could change an answer with
// verify clean (3 of 30 record flips at seed 1).
#include <doctest/doctest.h>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstring>
#include <map>

#include "db_test_util.h"
#include "engine/db/tables.h"
#include "storage/env.h"
#include "storage/keys.h"

using namespace mocapdb;
using namespace mocapdb::dbtest;
using mocapdb::testing::TempDir;

namespace {

std::uint64_t env_u64(const char* name, std::uint64_t fallback) {
  const char* v = std::getenv(name);
  return v && *v ? std::strtoull(v, nullptr, 10) : fallback;
}

// One located record of the undamaged file.
struct Located {
  std::string label;       // "motion/3", "models/1", "meta/state", ...
  std::string table;
  std::size_t offset = 0;  // of the value in the file
  std::size_t size = 0;
  std::size_t blob = 0;    // offset of an "MBLB" blob inside the value, 0 if none
  std::size_t blob_size = 0;
};

std::string label_of(std::string_view table, std::string_view key) {
  if (table != "meta" && table != "tags" && key.size() == 8) return std::string(table) + "/" + std::to_string(storage::load_u64_be(key));
  if (table != "meta" && table != "tags" && key.size() == 4) return std::string(table) + "/" + std::to_string(storage::load_u32_be(key));
  return std::string(table) + "/" + std::string(key);
}

// Finds every record value of >= 16 bytes (a sealed u64 of `checksums` and
// up) that occurs exactly once in the
// file image (LMDB stores a value contiguously, inline or on overflow pages).
std::vector<Located> locate_records(const std::filesystem::path& file, const std::string& image) {
  auto env = storage::Environment::open(file, storage::EnvOptions{});
  REQUIRE_MESSAGE(env.ok(), env.status().ToString());
  auto tables = db::Tables::open(**env);
  REQUIRE(tables.ok());
  auto txn = (*env)->begin_read();
  REQUIRE(txn.ok());
  std::vector<Located> out;
  for (const auto& [name, table] : tables->all()) {
    auto c = txn->cursor(table.with_seal(storage::SealMode::kNone));  // the stored bytes, seal included
    for (bool ok = c.first(); ok; ok = c.next()) {
      std::string_view v = c.value();
      if (v.size() < 16) continue;
      std::size_t at = image.find(v);
      if (at == std::string::npos || image.find(v, at + 1) != std::string::npos) continue;
      Located l{label_of(name, c.key()), std::string(name), at, v.size(), 0};
      // A blob is a FlatBuffer [ubyte] vector: its u32 length precedes "MBLB".
      if (auto b = v.find("MBLB"); b != std::string_view::npos && b >= 4) {
        std::uint32_t len = 0;
        std::memcpy(&len, v.data() + b - 4, 4);
        if (len >= 17 && b + len <= v.size()) {
          l.blob = b;
          l.blob_size = len;
        }
      }
      out.push_back(l);
    }
  }
  return out;
}

// Everything a user can read, rendered to strings for comparison.
struct Snapshot {
  std::map<ClipId, std::string> clip;     // metadata
  std::map<ClipId, std::string> identity; // metadata without the embedding state (what salvage keeps)
  std::map<ClipId, std::uint64_t> exported;
  std::map<ClipId, std::string> knn;      // exact k-NN by id (ids + distances)
  std::map<ClipId, std::string> knn_auto; // through the index
  std::vector<std::string> dump;
};

std::string render(const ClipInfo& c) {
  std::string s = c.name + "|" + c.source + "|" + c.format + "|" + std::to_string(c.fps) + "|" + std::to_string(c.frames) +
                  "|" + std::to_string(c.joints) + "|" + std::to_string(c.checksum) + "|" + c.convention + "|" +
                  std::to_string(c.height_m) + "|" + std::to_string(c.model_version) + "|" +
                  std::to_string(c.embedded_frames);
  for (const auto& [k, v] : c.tags) s += "|" + k + "=" + v;
  return s;
}

std::string render_identity(const ClipInfo& c) {
  std::string s = c.name + "|" + c.source + "|" + c.format + "|" + std::to_string(c.fps) + "|" +
                  std::to_string(c.frames) + "|" + std::to_string(c.joints) + "|" + std::to_string(c.checksum) + "|" +
                  c.convention + "|" + std::to_string(c.height_m) + "|" + std::to_string(c.imported_unix);
  for (const auto& [k, v] : c.tags) s += "|" + k + "=" + v;
  for (auto j : c.joint_map) s += "," + std::to_string(j);
  return s;
}

std::string render(const Result<QueryResult>& r) {
  if (!r.ok()) return "error";
  std::string s;
  for (const auto& h : r->hits) s += std::to_string(h.id) + ":" + std::to_string(h.distance) + ",";
  return s;
}

// Per read kind: answered identically, failed with Corruption, failed with
// another error, answered differently.
enum Answer { kSame = 0, kCorruptionError = 1, kOtherError = 2, kDifferent = 3 };
constexpr int kAnswers = 4;
enum ReadKind { kClips = 0, kExport = 1, kKnnExact = 2, kKnnIndex = 3, kDump = 4 };
constexpr int kReadKinds = 5;

struct ChildReport {
  int opened = 0;             // 0 refused, 1 opened
  int verify_status_ok = 0;   // verify() returned a report
  int problems = 0;           // verify problems
  int named = 0;              // a problem names the damaged record
  std::array<std::array<int, kAnswers>, kReadKinds> answers{};
  char first_problem[160] = {};
  char first_difference[160] = {};
  char first_other_error[160] = {};
  // salvage_database on the damaged file, then the copy read back.
  int salvage_ok = 0;
  int salvaged = 0, lost = 0;
  int copy_clean = 0;    // the copy's verify found nothing
  int kept_changed = 0;  // clips of the copy whose metadata or motion differ from the undamaged file's
  char salvage_error[160] = {};
};

ChildReport* g_report = nullptr;  // the child's report, for classify()

Answer classify(const Status& s) {
  if (s.IsCorruption()) return kCorruptionError;
  if (g_report && !g_report->first_other_error[0])
    std::snprintf(g_report->first_other_error, sizeof g_report->first_other_error, "%s", s.ToString().c_str());
  return kOtherError;
}

void note_difference(ChildReport& r, const std::string& what) {
  if (!r.first_difference[0]) std::snprintf(r.first_difference, sizeof r.first_difference, "%s", what.c_str());
}

void read_everything(Database& db, const Snapshot& pristine, ChildReport& r) {
  auto listed = db.clips();
  if (!listed.ok()) {
    ++r.answers[kClips][classify(listed.status())];
  } else {
    std::map<ClipId, std::string> now;
    for (const auto& c : *listed) now[c.id] = render(c);
    bool same = now == pristine.clip;
    ++r.answers[kClips][same ? kSame : kDifferent];
    if (!same) note_difference(r, "clips() list");
  }
  for (const auto& [id, hash] : pristine.exported) {
    auto text = db.export_bvh(id);
    if (!text.ok()) {
      ++r.answers[kExport][classify(text.status())];
      continue;
    }
    bool same = fnv1a(*text) == hash;
    ++r.answers[kExport][same ? kSame : kDifferent];
    if (!same) note_difference(r, "export " + std::to_string(id));
  }
  QueryParams exact;
  exact.mode = "exact";
  for (int pass = 0; pass < 2; ++pass) {
    const auto& want = pass == 0 ? pristine.knn : pristine.knn_auto;
    for (const auto& [id, hits] : want) {
      QueryInput q;
      q.id = id;
      auto got = db.knn(q, 5, pass == 0 ? exact : QueryParams{});
      ReadKind kind = pass == 0 ? kKnnExact : kKnnIndex;
      if (!got.ok()) {
        ++r.answers[kind][classify(got.status())];
        continue;
      }
      bool same = render(got) == hits;
      ++r.answers[kind][same ? kSame : kDifferent];
      if (!same) note_difference(r, "knn " + std::to_string(id) + (pass ? " (index)" : " (exact)"));
    }
  }
  std::vector<std::string> lines;
  Status d = db.dump(DumpOptions{}, [&](std::string_view l) { lines.emplace_back(l); });
  if (!d.ok()) {
    ++r.answers[kDump][classify(d)];
  } else {
    bool same = lines == pristine.dump;
    ++r.answers[kDump][same ? kSame : kDifferent];
    if (!same) note_difference(r, "dump");
  }
}

Snapshot take_snapshot(Database& db) {
  Snapshot s;
  auto listed = db.clips();
  REQUIRE(listed.ok());
  QueryParams exact;
  exact.mode = "exact";
  std::size_t n = 0;
  for (const auto& c : *listed) {
    s.clip[c.id] = render(c);
    s.identity[c.id] = render_identity(c);
    auto text = db.export_bvh(c.id);
    REQUIRE(text.ok());
    s.exported[c.id] = fnv1a(*text);
    if (n++ % 4 == 0) {
      QueryInput q;
      q.id = c.id;
      s.knn[c.id] = render(db.knn(q, 5, exact));
      s.knn_auto[c.id] = render(db.knn(q, 5, QueryParams{}));
    }
  }
  REQUIRE(db.dump(DumpOptions{}, [&](std::string_view l) { s.dump.emplace_back(l); }).ok());
  return s;
}

// What salvage makes of the damaged file: every clip it keeps must read as
// in the undamaged file (metadata, and the motion through export).
void salvage_and_compare(const std::filesystem::path& file, const Snapshot& pristine, ChildReport& r) {
  const std::filesystem::path copy = file.string() + ".salvaged";
  std::filesystem::remove(copy);
  std::filesystem::remove(copy.string() + "-lock");
  auto s = salvage_database(file, copy);
  if (!s.ok()) {
    std::snprintf(r.salvage_error, sizeof r.salvage_error, "%s", s.status().ToString().c_str());
    return;
  }
  r.salvage_ok = 1;
  r.salvaged = static_cast<int>(s->clips_salvaged);
  r.lost = static_cast<int>(s->lost.size());
  Options o;
  o.no_sync = true;
  o.threads = 1;
  o.create_if_missing = false;
  auto db = Database::open(copy, o);
  if (!db.ok()) {
    std::snprintf(r.salvage_error, sizeof r.salvage_error, "copy: %s", db.status().ToString().c_str());
    return;
  }
  auto v = (*db)->verify();
  r.copy_clean = v.ok() && v->ok();
  auto listed = (*db)->clips();
  if (!listed.ok()) {
    ++r.kept_changed;
    return;
  }
  for (const auto& c : *listed) {
    auto it = pristine.identity.find(c.id);
    auto text = (*db)->export_bvh(c.id);
    if (it == pristine.identity.end() || it->second != render_identity(c) || !text.ok() ||
        fnv1a(*text) != pristine.exported.at(c.id))
      ++r.kept_changed;
  }
}

[[noreturn]] void child_read(const std::filesystem::path& file, const Snapshot& pristine, const std::string& target,
                             int fd) {
  ChildReport r;
  g_report = &r;
  Options o;
  o.no_sync = true;
  o.threads = 1;
  o.create_if_missing = false;
  {
  auto db = Database::open(file, o);
  if (db.ok()) {
    r.opened = 1;
    auto v = (*db)->verify();
    if (v.ok()) {
      r.verify_status_ok = 1;
      r.problems = static_cast<int>(v->problems.size());
      for (const auto& p : v->problems) r.named |= !target.empty() && p.find(target) != std::string::npos;
      if (!v->problems.empty())
        std::snprintf(r.first_problem, sizeof r.first_problem, "%s", v->problems.front().c_str());
    } else {
      std::snprintf(r.first_problem, sizeof r.first_problem, "%s", v.status().ToString().c_str());
      r.named = !target.empty() && v.status().message().find(target) != std::string::npos;
    }
    read_everything(**db, pristine, r);
  }
  }  // closed: salvage opens the file itself
  salvage_and_compare(file, pristine, r);
  if (::write(fd, &r, sizeof r) != static_cast<ssize_t>(sizeof r)) ::_exit(3);
  ::_exit(0);
}

enum Damage { kFlipInRecord = 0, kZeroInRecord, kFlipInBlob, kFlipAnywhere, kZeroAnywhere, kTruncate };
constexpr int kDamages = 6;
const std::array<std::string, kDamages> kDamageNames = {"flip in record", "zero 16 B in record", "flip in blob",
                                      "flip anywhere", "zero 64 B anywhere", "truncate"};

// Applies damage `kind` to a copy of `image`; sets `target` to the damaged
// record's label when the damage is inside a located record.
std::string damage(const std::string& image, const std::vector<Located>& recs, Damage kind, std::mt19937_64& rng,
                   std::string& target, std::string& table, bool& contained, bool& changed) {
  std::string out = image;
  contained = changed = true;
  target.clear();
  table.clear();
  auto in_record = [&](bool blob_only) -> std::size_t {
    for (;;) {
      const Located& l = recs[rng() % recs.size()];
      if (blob_only && !l.blob) continue;
      target = l.label;
      table = l.table;
      if (blob_only) return l.offset + l.blob + rng() % l.blob_size;
      return l.offset + rng() % l.size;
    }
  };
  switch (kind) {
    case kFlipInRecord: out[in_record(false)] ^= static_cast<char>(1u << (rng() % 8)); break;
    case kFlipInBlob: out[in_record(true)] ^= static_cast<char>(1u << (rng() % 8)); break;
    case kZeroInRecord: {
      std::size_t at = in_record(false);
      std::memset(out.data() + at, 0, std::min<std::size_t>(16, out.size() - at));
      // A run that goes past the value's end may hit the next node's header
      // (key, size) instead: detected, but named as that record. (Named or
      // not, a changed answer with verify clean still fails: "silent".)
      const Located* l = nullptr;
      for (const Located& r : recs)
        if (at >= r.offset && at < r.offset + r.size) l = &r;
      contained = l != nullptr && at + 16 <= l->offset + l->size;
      // Bytes that were zero already are no damage (padding, raw blobs).
      changed = out.compare(at, 16, image, at, 16) != 0;
      break;
    }
    case kFlipAnywhere: out[rng() % out.size()] ^= static_cast<char>(1u << (rng() % 8)); break;
    case kZeroAnywhere: {
      std::size_t at = rng() % out.size();
      std::memset(out.data() + at, 0, std::min<std::size_t>(64, out.size() - at));
      break;
    }
    case kTruncate: out.resize(rng() % out.size()); break;
  }
  return out;
}

// Reads `file` in a child process; false when the child died.
bool read_in_child(const std::filesystem::path& file, const Snapshot& pristine, const std::string& target,
                   ChildReport& r) {
  int fds[2];
  REQUIRE(::pipe(fds) == 0);
  std::fflush(nullptr);
  pid_t pid = ::fork();
  REQUIRE(pid >= 0);
  if (pid == 0) {
    ::close(fds[0]);
    child_read(file, pristine, target, fds[1]);
  }
  ::close(fds[1]);
  bool got = ::read(fds[0], &r, sizeof r) == static_cast<ssize_t>(sizeof r);
  ::close(fds[0]);
  int status = 0;
  REQUIRE(::waitpid(pid, &status, 0) == pid);
  return got;
}

std::filesystem::path build_survey_database(const TempDir& dir) {
  auto file = dir / "pristine.mocapdb";
  auto db = open_db(file);
  auto files = generate_clips(dir / "clips", 20, 11);
  files.push_back(testing::fixture("cmu/asf-amc/backflip.amc"));
  ImportOptions io;
  io.tags.fixed["kind"] = "survey";
  io.tags.name_pattern = "gen_{n}";
  auto rep = db->import(files, io);
  REQUIRE_MESSAGE(rep.ok(), rep.status().ToString());
  REQUIRE(rep->inserted.size() == files.size());
  REQUIRE(db->build(small_build()).ok());
  return file;
}

}  // namespace

TEST_CASE("corruption: damaged database files never crash the engine's readers silently or return changed answers") {
  const std::uint64_t trials = env_u64("MOCAPDB_CORRUPTION_TRIALS", std::getenv("MOCAPDB_QUICK") ? 60 : 180);
  // A fixed default seed keeps CI repeatable (LMDB's own aborts on a damaged
  // branch page are counted, below a bound).
  const std::uint64_t seed = env_u64("MOCAPDB_CORRUPTION_SEED", 1);
  TempDir dir;
  auto file = build_survey_database(dir);
  Snapshot pristine;
  {
    auto db = open_db(file);
    auto v = db->verify();
    REQUIRE(v.ok());
    REQUIRE(v->ok());
    pristine = take_snapshot(*db);
  }
  const std::string image = read_file(file);
  auto recs = locate_records(file, image);
  REQUIRE(recs.size() > 40);
  std::map<std::string, int> located_tables;
  for (const auto& l : recs) ++located_tables[l.table];
  std::string located;
  for (const auto& [t, n] : located_tables) located += t + ":" + std::to_string(n) + " ";
  MESSAGE("corruption survey: file " << image.size() << " bytes, " << recs.size() << " located records (" << located
                                     << "), seed " << seed);

  // The oracle itself: an undamaged copy reads exactly like the original.
  {
    auto copy = dir / "copy.mocapdb";
    write_file(copy, image);
    ChildReport r;
    REQUIRE(read_in_child(copy, pristine, "", r));
    REQUIRE(r.opened);
    CHECK_MESSAGE(r.problems == 0, r.first_problem);
    CHECK_MESSAGE(r.first_difference[0] == 0, r.first_difference);
  }
  std::mt19937_64 rng(seed);
  // Per damage kind: crashed, refused at open, verify detected, no effect
  // anywhere, silent (verify clean but an answer differs).
  struct Tally {
    int trials = 0, crashed = 0, refused = 0, detected = 0, named = 0, targeted = 0, no_effect = 0, silent = 0;
    std::array<std::array<int, kAnswers>, kReadKinds> answers{};
  };
  std::array<Tally, kDamages> tally{};
  int record_missed = 0, query_garbage = 0, other_error_shown = 0;
  // Salvage: copies written, clips kept and lost, kept clips that changed,
  // copies verify flagged, in-record damage that cost more than its clip.
  int salvage_ok = 0, salvage_failed = 0, salvaged = 0, lost = 0, kept_changed = 0, copy_unclean = 0, lost_too_many = 0;
  std::string first_salvage_error;
  auto damaged = dir / "damaged.mocapdb";
  for (std::uint64_t t = 0; t < trials; ++t) {
    auto kind = static_cast<Damage>(t % kDamages);
    std::string target, table;
    std::filesystem::remove(damaged);
    std::filesystem::remove(damaged.string() + "-lock");
    bool contained = true, changed = true;
    write_file(damaged, damage(image, recs, kind, rng, target, table, contained, changed));
    ChildReport r;
    bool got = read_in_child(damaged, pristine, target, r);
    Tally& k = tally[kind];
    ++k.trials;
    if (!got) {
      ++k.crashed;
      MESSAGE("trial " << t << " (" << kDamageNames[kind] << ", " << (target.empty() ? "-" : target)
                       << "): reader died");
      continue;
    }
    const bool in_record = kind == kFlipInBlob || kind == kFlipInRecord || kind == kZeroInRecord;
    if (r.salvage_ok) {
      ++salvage_ok;
      salvaged += r.salvaged;
      lost += r.lost;
      kept_changed += r.kept_changed;
      copy_unclean += !r.copy_clean;
      // Damage inside one record costs at most the clip it belongs to.
      if (in_record && contained && r.lost > 1) {
        ++lost_too_many;
        MESSAGE("trial " << t << ": damage in " << target << " cost salvage " << r.lost << " clips");
      }
      if (r.kept_changed || !r.copy_clean)
        MESSAGE("trial " << t << " (" << kDamageNames[kind] << ", " << (target.empty() ? "-" : target)
                         << "): salvage kept " << r.kept_changed << " changed clips, copy verify "
                         << (r.copy_clean ? "clean" : "not clean") << " " << r.salvage_error);
    } else {
      ++salvage_failed;
      if (first_salvage_error.empty())
        first_salvage_error = "trial " + std::to_string(t) + " (" + kDamageNames[kind] + "): " + r.salvage_error;
    }
    if (!r.opened) {
      ++k.refused;
      continue;
    }
    bool differs = false;
    for (int rk = 0; rk < kReadKinds; ++rk) {
      for (int a = 0; a < kAnswers; ++a) k.answers[rk][a] += r.answers[rk][a];
      differs |= r.answers[rk][kDifferent] > 0;
    }
    const bool detected = !r.verify_status_ok || r.problems > 0;
    if (r.first_other_error[0] && !other_error_shown++)
      MESSAGE("trial " << t << " (" << kDamageNames[kind] << ", " << (target.empty() ? "-" : target)
                       << "): a read failed with a non-Corruption status: " << r.first_other_error);
    if (!target.empty()) ++k.targeted;
    if (detected) {
      ++k.detected;
      k.named += r.named;
    } else if (differs) {
      ++k.silent;
      MESSAGE("trial " << t << " (" << kDamageNames[kind] << ", " << (target.empty() ? "-" : target)
                       << "): verify clean but " << r.first_difference);
    } else {
      ++k.no_effect;
    }
    // Damage inside a record (blob or not) is always caught, and named by its
    // key when it stays inside the record.
    if (in_record && changed && !(detected && (r.named || !contained))) {
      ++record_missed;
      MESSAGE("trial " << t << ": damage in " << target << " not named by verify: " << r.first_problem);
    }
    // Queries answer exactly as before, or fail; never a changed answer
    // unless verify saw the damage.
    if (!detected && (r.answers[kKnnExact][kDifferent] || r.answers[kKnnIndex][kDifferent])) ++query_garbage;
  }
  int crashed = 0, silent = 0, total = 0;
  for (int kind = 0; kind < kDamages; ++kind) {
    const Tally& k = tally[kind];
    crashed += k.crashed;
    silent += k.silent;
    total += k.trials;
    auto row = [&](int rk) {
      return std::to_string(k.answers[rk][kSame]) + "/" + std::to_string(k.answers[rk][kCorruptionError]) + "/" +
             std::to_string(k.answers[rk][kOtherError]) + "/" + std::to_string(k.answers[rk][kDifferent]);
    };
    MESSAGE(kDamageNames[kind] << ": " << k.trials << " trials; reader died " << k.crashed << ", open refused "
                               << k.refused << ", verify detected " << k.detected << " (named the record in "
                               << k.named << " of " << k.targeted << " targeted), no effect " << k.no_effect
                               << ", silent " << k.silent << " | answers same/Corruption/other error/different: clips "
                               << row(kClips) << ", export " << row(kExport) << ", knn exact " << row(kKnnExact)
                               << ", knn index " << row(kKnnIndex) << ", dump " << row(kDump));
  }
  MESSAGE("corruption survey: " << total << " trials, " << crashed << " reader deaths (LMDB), " << silent
                                << " silent changes, " << record_missed << " record damages missed, seed " << seed);
  MESSAGE("salvage: " << salvage_ok << " copies written (" << salvaged << " clips kept, " << lost << " lost), "
                      << salvage_failed << " refused"
                      << (first_salvage_error.empty() ? std::string() : ", first: " + first_salvage_error));
  CHECK_MESSAGE(kept_changed == 0, "seed " << seed);
  CHECK_MESSAGE(copy_unclean == 0, "seed " << seed);
  CHECK_MESSAGE(lost_too_many == 0, "seed " << seed);
  CHECK_MESSAGE(record_missed == 0, "seed " << seed);
  CHECK_MESSAGE(silent == 0, "seed " << seed);
  CHECK_MESSAGE(query_garbage == 0, "seed " << seed);
  // LMDB 0.9 has no page checksums: a damaged branch page can abort it
  // (storage/FORMAT.md measures ~0.3-2 %); more than 5 % is a regression.
  CHECK_MESSAGE(crashed * 20 <= total, "seed " << seed);
}

namespace {

// Flips one byte in the middle of the record `label` of a closed database file.
void damage_record(const std::filesystem::path& file, const std::string& label) {
  const std::string image = read_file(file);
  for (const Located& l : locate_records(file, image)) {
    if (l.label != label) continue;
    std::string damaged = image;
    damaged[l.offset + l.size / 2] = static_cast<char>(damaged[l.offset + l.size / 2] ^ 0x10);
    write_file(file, damaged);
    return;
  }
  FAIL("no located record " << label);
}

}  // namespace

TEST_CASE("corruption: build rebuilds a damaged kept index, and refuses a damaged clip record it cannot mend") {
  TempDir dir;
  const auto file = dir / "db.mocapdb";
  ClipId victim = 0;
  {
    auto db = open_db(file);
    ImportOptions tagged;
    tagged.tags.fixed["set"] = "cmu";  // tag entries name every clip: rm must find the victim's by a scan
    REQUIRE(db->import(cmu_files(), tagged).ok());
    REQUIRE(db->build(small_build()).ok());
    victim = db->clips()->back().id;
  }
  damage_record(file, "refdist/" + std::to_string(victim));
  {
    auto db = open_db(file);
    auto before = db->verify();
    REQUIRE(before.ok());
    REQUIRE_FALSE(before->ok());
    auto built = db->build(small_build());
    REQUIRE_MESSAGE(built.ok(), built.status().ToString());
    CHECK(built->index_damaged);  // before: a build kept the damaged index, and queries went on failing
    CHECK(built->index_version == 2);
    auto after = db->verify();
    REQUIRE(after.ok());
    CHECK_MESSAGE(after->ok(), first_problem(*after));
    QueryInput q;
    q.id = victim;
    auto hit = db->knn(q, 1, QueryParams{});
    CHECK_MESSAGE(hit.ok(), hit.status().ToString());
    auto again = db->build(small_build());
    REQUIRE(again.ok());
    CHECK_FALSE(again->index_damaged);
  }
  damage_record(file, "clips/" + std::to_string(victim));
  auto db = open_db(file);
  auto refused = db->build(small_build());
  REQUIRE_FALSE(refused.ok());
  CHECK(refused.status().IsCorruption());
  CHECK(refused.status().message().find("clips/" + std::to_string(victim)) != std::string::npos);
  CHECK(refused.status().message().find("salvage") != std::string::npos);
  // rm mends it: the entries the damaged record cannot name are found by a scan.
  // Listing and stats go on around it, naming it (before: both failed).
  CHECK(db->clips().status().IsCorruption());  // unless the caller takes the damaged ids
  std::vector<ClipId> damaged;
  auto listed = db->clips({}, &damaged);
  REQUIRE_MESSAGE(listed.ok(), listed.status().ToString());
  CHECK(listed->size() == cmu_files().size() - 1);
  CHECK(damaged == std::vector<ClipId>{victim});
  for (const ClipInfo& c : *listed) CHECK(c.id != victim);
  std::vector<ClipId> damaged_filtered;
  auto tagged_only = db->clips({{"set", "cmu"}}, &damaged_filtered);
  REQUIRE(tagged_only.ok());
  CHECK(tagged_only->size() == cmu_files().size() - 1);
  CHECK(damaged_filtered == std::vector<ClipId>{victim});  // its tags are unknown: named whatever the filter
  auto counted = db->stats();
  REQUIRE_MESSAGE(counted.ok(), counted.status().ToString());
  CHECK(counted->clips == cmu_files().size());
  CHECK(counted->damaged_clip_records == std::vector<ClipId>{victim});
  CHECK(counted->search_state_problem.find("clips/" + std::to_string(victim)) != std::string::npos);
  Status removed = db->remove(victim);
  REQUIRE_MESSAGE(removed.ok(), removed.ToString());  // before: Corruption, only salvage could drop it
  auto mended = db->verify();
  REQUIRE(mended.ok());
  CHECK_MESSAGE(mended->ok(), first_problem(*mended));
  auto st = db->stats();
  REQUIRE(st.ok());
  CHECK(st->clips == cmu_files().size() - 1);
  CHECK(st->damaged_clip_records.empty());
  CHECK(db->build(small_build()).ok());
}
