// Names and tags from input are data: a clip named "..", tags holding
// "../", "/", quotes, control characters and invalid UTF-8 never form a
// path and come out JSON-escaped. export and dump write exactly where they
// are told (or to stdout) and nowhere else. New files respect the umask.
#include <doctest/doctest.h>

#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <cstdio>
#include <set>

#include "db_test_util.h"
#include "engine/db/records.h"

using namespace mocapdb;
using namespace mocapdb::dbtest;
using mocapdb::testing::TempDir;

namespace {

const std::string kHostileValue = std::string("../../escape/\"quoted\"\\ back\ttab\x01\x7f end \xff\xfe");

// Every file below `root`, relative.
std::set<std::string> tree(const std::filesystem::path& root) {
  std::set<std::string> out;
  for (const auto& e : std::filesystem::recursive_directory_iterator(root))
    out.insert(std::filesystem::relative(e.path(), root).string());
  return out;
}

// A database holding one clip from a file named "...bvh" (stem ".."),
// tagged with hostile text through a manifest.
std::filesystem::path hostile_database(const TempDir& dir, ClipId* id) {
  auto src = dir / "input";
  std::filesystem::create_directories(src);
  auto clip = src / "...bvh";
  std::filesystem::copy_file(generate_clips(dir / "gen", 1, 5).front(), clip);
  write_file(src / "manifest.csv", "file,path,quote\n...bvh,\"" + std::string("../../etc/passwd") + "\",\"" +
                                       std::string("a \"\"b\"\" /c") + "\"\n");
  auto file = dir / "db.mocapdb";
  auto db = open_db(file);
  ImportOptions io;
  io.tags.manifest = src / "manifest.csv";
  io.tags.fixed["hostile"] = kHostileValue;
  auto rep = db->import(std::vector<std::filesystem::path>{clip}, io);
  REQUIRE_MESSAGE(rep.ok(), rep.status().ToString());
  REQUIRE(rep->inserted.size() == 1);
  *id = rep->inserted[0];
  auto info = db->clip(*id);
  REQUIRE(info.ok());
  CHECK(info->name == "..");
  CHECK(info->tags.at("path") == "../../etc/passwd");
  CHECK(info->tags.at("quote") == "a \"b\" /c");
  CHECK(info->tags.at("hostile") == kHostileValue);
  return file;
}

}  // namespace

TEST_CASE("security: hostile clip names and tags are data in dump and export") {
  TempDir dir;
  ClipId id = 0;
  auto file = hostile_database(dir, &id);
  auto db = open_db(file, true, true);
  auto text = db->export_bvh(id);
  REQUIRE(text.ok());
  CHECK(text->rfind("HIERARCHY", 0) == 0);
  // Every dump line is one JSON object; the hostile text is escaped inside it.
  std::size_t lines = 0;
  bool found = false;
  Status s = db->dump(DumpOptions{}, [&](std::string_view line) {
    ++lines;
    CHECK(line.find('\n') == std::string_view::npos);
    auto j = nlohmann::json::parse(line, nullptr, false);
    REQUIRE_FALSE(j.is_discarded());
    if (j["table"] == "clips") {
      found = true;
      CHECK(j["value"]["name"] == "..");
      CHECK(j["value"]["tags"]["path"] == "../../etc/passwd");
      // Invalid UTF-8 is replaced (U+FFFD), the rest kept verbatim.
      std::string hostile = j["value"]["tags"]["hostile"];
      CHECK(hostile.rfind("../../escape/\"quoted\"\\ back\ttab\x01\x7f end ", 0) == 0);
    }
  });
  REQUIRE(s.ok());
  CHECK(found);
  CHECK(lines > 5);
}

TEST_CASE("security: the CLI's export and dump write only where told; --json output is escaped") {
  auto cli = cli_binary();
  if (!std::filesystem::exists(cli)) {
    WARN_MESSAGE(false, "CLI not built at " << cli.string() << " (build target mocapdb_cli): CLI part skipped");
    return;
  }
  TempDir dir;
  ClipId id = 0;
  auto file = hostile_database(dir, &id);
  auto work = dir / "work";
  std::filesystem::create_directories(work / "out");
  const auto before = tree(dir.path());
  std::string out;
  CHECK(run_cli(work, {"export", file.string(), std::to_string(id), "-o", "out/clip.bvh"}, out) == 0);
  CHECK(run_cli(work, {"export", file.string(), std::to_string(id)}, out) == 0);
  CHECK(out.rfind("HIERARCHY", 0) == 0);
  CHECK(run_cli(work, {"dump", file.string()}, out) == 0);
  CHECK(out.find("../../etc/passwd") != std::string::npos);
  auto after = tree(dir.path());
  std::set<std::string> created;
  for (const auto& p : after)
    if (!before.count(p)) created.insert(p);
  CHECK(created == std::set<std::string>{"work/out/clip.bvh"});
  // ls --json / show --json: one parseable object per line.
  for (const auto& cmd : {std::vector<std::string>{"ls", file.string(), "--json"},
                          std::vector<std::string>{"show", file.string(), std::to_string(id), "--json"}}) {
    int code = run_cli(work, cmd, out);
    CHECK_MESSAGE(code == 0, cmd[0] << " exit code " << code);
    std::istringstream in(out);
    std::string line;
    std::size_t parsed = 0;
    while (std::getline(in, line)) {
      auto j = nlohmann::json::parse(line, nullptr, false);
      CHECK_MESSAGE(!j.is_discarded(), cmd[0] << ": not JSON: " << line);
      parsed += !j.is_discarded();
    }
    CHECK(parsed >= 1);
  }
}

TEST_CASE("security: a new database file respects the umask") {
  TempDir dir;
  mode_t old = ::umask(027);
  { auto db = open_db(dir / "db.mocapdb"); }
  ::umask(old);
  struct stat st {};
  REQUIRE(::stat((dir / "db.mocapdb").c_str(), &st) == 0);
  CHECK((st.st_mode & 027) == 0);
  REQUIRE(::stat((dir / "db.mocapdb-lock").c_str(), &st) == 0);
  CHECK((st.st_mode & 002) == 0);
}

TEST_CASE("security: clip and joint names holding NUL bytes survive encode/decode whole") {
  ClipInfo c;
  c.id = 7;
  c.name = std::string("a\0b", 3);
  c.source = std::string("dir/\0x.bvh", 10);
  c.tags[std::string("k\0", 2)] = std::string("v\0w", 3);
  auto back = db::decode_clip(db::encode_clip(c, 0), "clips/7");
  REQUIRE_MESSAGE(back.ok(), back.status().ToString());
  CHECK(back->name == c.name);
  CHECK(back->source == c.source);
  CHECK(back->tags == c.tags);
  io::Motion m;
  m.joints.resize(1);
  m.joints[0].name = std::string("Hips\0evil", 9);
  m.frame_time = 0.01;
  auto mb = db::decode_motion(db::encode_motion(m), "motion/7");
  REQUIRE_MESSAGE(mb.ok(), mb.status().ToString());
  REQUIRE(mb->joints.size() == 1);
  CHECK(mb->joints[0].name == m.joints[0].name);
}
