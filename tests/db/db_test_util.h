// Helpers shared by the database-level reliability tests (crash, corruption,
// concurrency, security): the CMU fixtures, a pool of generated clips cut
// from the fixture BVH files, and small build parameters.
#pragma once

#include <doctest/doctest.h>

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <memory>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "mocapdb/database.h"
#include "test_support.h"

namespace mocapdb::dbtest {

inline std::vector<std::filesystem::path> cmu_files() {
  std::vector<std::filesystem::path> files;
  for (const auto& e : std::filesystem::recursive_directory_iterator(testing::fixture("cmu"))) {
    auto ext = e.path().extension().string();
    if (ext == ".bvh" || ext == ".amc") files.push_back(e.path());
  }
  std::sort(files.begin(), files.end());
  return files;
}

inline std::string read_file(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

inline void write_file(const std::filesystem::path& p, std::string_view text) {
  std::ofstream out(p, std::ios::binary | std::ios::trunc);
  out.write(text.data(), static_cast<std::streamsize>(text.size()));
  REQUIRE_MESSAGE(out.good(), "cannot write " << p.string());
}

// The clip checksum the engine stores: 64-bit FNV-1a of the file bytes
// (engine/db/database_impl.h, content_hash).
inline std::uint64_t fnv1a(std::string_view bytes, std::uint64_t h = 1469598103934665603ull) {
  for (unsigned char c : bytes) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return h;
}

// Writes `count` distinct BVH clips "gen_<i>.bvh" into dir: each is a seeded
// window (120..360 frames) of one of the CMU fixture BVH files, with that
// file's hierarchy. No two share (source, start, length), so contents differ.
inline std::vector<std::filesystem::path> generate_clips(const std::filesystem::path& dir, std::size_t count,
                                                         std::uint64_t seed) {
  struct Source {
    std::string header;              // HIERARCHY ... up to and excluding "MOTION"
    std::vector<std::string> rows;   // frame lines
  };
  std::vector<Source> sources;
  for (const char* name : {"cmu/bvh/131_01.bvh", "cmu/bvh/131_02.bvh", "cmu/bvh/131_03.bvh"}) {
    std::istringstream in(read_file(testing::fixture(name)));
    Source s;
    std::string line;
    bool motion = false;
    int skip = 0;
    while (std::getline(in, line)) {
      if (!motion) {
        if (line.rfind("MOTION", 0) == 0) {
          motion = true;
          skip = 2;  // Frames:, Frame Time:
        } else {
          s.header += line + "\n";
        }
      } else if (skip > 0) {
        --skip;
      } else if (!line.empty()) {
        s.rows.push_back(line);
      }
    }
    REQUIRE(s.rows.size() > 400);
    sources.push_back(std::move(s));
  }
  std::filesystem::create_directories(dir);
  std::mt19937_64 rng(seed);
  std::vector<std::filesystem::path> out;
  std::vector<std::uint64_t> used;
  while (out.size() < count) {
    std::size_t src = rng() % sources.size();
    std::size_t len = 120 + rng() % 241;
    std::size_t start = rng() % (sources[src].rows.size() - len);
    std::uint64_t key = (src << 40) | (start << 20) | len;
    if (std::find(used.begin(), used.end(), key) != used.end()) continue;
    used.push_back(key);
    std::string text = sources[src].header + "MOTION\nFrames: " + std::to_string(len) + "\nFrame Time: .0083333\n";
    for (std::size_t i = start; i < start + len; ++i) text += sources[src].rows[i] + "\n";
    auto path = dir / ("gen_" + std::to_string(out.size()) + ".bvh");
    write_file(path, text);
    out.push_back(path);
  }
  return out;
}

inline std::unique_ptr<Database> open_db(const std::filesystem::path& file, bool no_sync = true,
                                         bool read_only = false) {
  Options o;
  o.no_sync = no_sync;
  o.read_only = read_only;
  o.threads = 1;
  auto db = Database::open(file, o);
  REQUIRE_MESSAGE(db.ok(), file.string() << ": " << db.status().ToString());
  return std::move(db).value();
}

// sample_frames must not exceed the feature frames stored (~10-30 per
// generated clip). With hub radii (off by default), so the tests built on it
// (search state, crash, corruption) carry and check them too.
inline BuildOptions small_build(std::size_t sample_frames = 400) {
  BuildOptions b;
  b.sample_frames = sample_frames;
  b.references = 4;
  b.per_clip_refs = 2;
  b.hub_neighbors = 10;
  return b;
}

inline std::string first_problem(const VerifyReport& r) { return r.problems.empty() ? "" : r.problems.front(); }

// The CLI binary beside this test binary's build tree, if built.
inline std::filesystem::path cli_binary() {
  std::error_code ec;
  auto self = std::filesystem::read_symlink("/proc/self/exe", ec);
  return ec ? std::filesystem::path() : self.parent_path().parent_path() / "tools" / "mocapdb";
}

// Runs the CLI with `args` in `cwd`; returns the exit code, stdout in `out`.
inline int run_cli(const std::filesystem::path& cwd, const std::vector<std::string>& args, std::string& out,
                   std::string* err = nullptr) {
  auto capture = cwd / ".." / "cli-stdout";
  auto capture_err = cwd / ".." / "cli-stderr";
  std::fflush(nullptr);
  pid_t pid = ::fork();
  REQUIRE(pid >= 0);
  if (pid == 0) {
    if (::chdir(cwd.c_str()) != 0) ::_exit(120);
    if (!std::freopen(capture.c_str(), "w", stdout)) ::_exit(121);
    if (err != nullptr && !std::freopen(capture_err.c_str(), "w", stderr)) ::_exit(123);
    std::vector<char*> argv;
    std::string bin = cli_binary().string();
    argv.push_back(bin.data());
    std::vector<std::string> copy = args;
    for (auto& a : copy) argv.push_back(a.data());
    argv.push_back(nullptr);
    ::execv(bin.c_str(), argv.data());
    ::_exit(122);
  }
  int status = 0;
  REQUIRE(::waitpid(pid, &status, 0) == pid);
  out = read_file(capture);
  std::filesystem::remove(capture);
  if (err != nullptr) {
    *err = read_file(capture_err);
    std::filesystem::remove(capture_err);
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

}  // namespace mocapdb::dbtest
