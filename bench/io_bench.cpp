// bench_io: reader and writer throughput on the real data, one core, files
// preloaded into memory (the disk is not measured), db_bench style:
// configuration first, then one line per workload with ratios against
// baselines measured in the same run.
//
//   bench_io [--data DIR] [--passes N]
//
// DIR defaults to $MOCAPDB_DATA, else ../shared/data. Workloads:
//   newline_scan   memchr over every byte (memory-bandwidth ceiling)
//   strtod_tokens  naive baseline: strtod on every whitespace token
//   parse_bvh      the reader, all Bandai + CMU BVH files
//   write_bvh      the writer on the parsed motions (MB of BVH produced)
//   parse_asf_amc  the CMU ASF/AMC clips
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <string>
#include <vector>

#include "engine/io/asf_amc_reader.h"
#include "engine/io/bvh_reader.h"
#include "engine/io/bvh_writer.h"

namespace mocapdb::io {
namespace {

namespace fs = std::filesystem;

struct Config {
  fs::path data;
  int passes = 3;
};

struct Clip {
  std::string name;
  std::string text;
  std::string asf_text;  // ASF/AMC only
};

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

std::vector<Clip> load(const fs::path& dir, const std::string& ext) {
  std::vector<fs::path> paths;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (e.path().extension() == ext) paths.push_back(e.path());
  }
  std::sort(paths.begin(), paths.end());
  std::vector<Clip> clips;
  for (const fs::path& p : paths) clips.push_back({p.string(), slurp(p), {}});
  return clips;
}

std::size_t total_bytes(const std::vector<Clip>& clips) {
  std::size_t n = 0;
  for (const Clip& c : clips) n += c.text.size();
  return n;
}

// Best wall time (seconds) of `passes` runs of `body`.
double best_seconds(int passes, const std::function<void()>& body) {
  double best = 1e300;
  for (int i = 0; i < passes; ++i) {
    auto t0 = std::chrono::steady_clock::now();
    body();
    std::chrono::duration<double> d = std::chrono::steady_clock::now() - t0;
    best = std::min(best, d.count());
  }
  return best;
}

void report(const char* name, double seconds, std::size_t bytes, std::size_t clips, double baseline_mbps) {
  double mbps = static_cast<double>(bytes) / 1e6 / seconds;
  std::printf("%-14s %9.1f MB/s %9.0f clips/s %8.3f s", name, mbps, static_cast<double>(clips) / seconds, seconds);
  if (baseline_mbps > 0) std::printf("   x%.2f vs strtod_tokens", mbps / baseline_mbps);
  std::printf("\n");
}

volatile std::size_t g_sink;  // keeps the baselines from being optimised away

std::size_t strtod_all_tokens(const std::string& text) {
  std::size_t n = 0;
  const char* p = text.c_str();
  while (*p) {
    while (*p == ' ' || *p == '\t' || *p == '\r' || *p == '\n') ++p;
    if (!*p) break;
    char* end = nullptr;
    double v = std::strtod(p, &end);
    if (end == p) {
      while (*p && *p != ' ' && *p != '\t' && *p != '\r' && *p != '\n') ++p;
    } else {
      n += v != 0;
      p = end;
    }
  }
  return n;
}

int run(const Config& cfg) {
  std::vector<Clip> bvh = load(cfg.data / "bandai", ".bvh");
  std::vector<Clip> cmu = load(cfg.data / "cmu" / "bvh", ".bvh");
  bvh.insert(bvh.end(), cmu.begin(), cmu.end());
  std::vector<Clip> amc = load(cfg.data / "cmu" / "asf-amc", ".amc");
  for (Clip& c : amc) {
    Result<fs::path> asf = find_asf_for_amc(c.name);
    if (asf.ok()) c.asf_text = slurp(*asf);
  }
  const std::size_t bvh_bytes = total_bytes(bvh);
  const std::size_t amc_bytes = total_bytes(amc);
  std::printf("data:       %s\n", cfg.data.string().c_str());
  std::printf("bvh files:  %zu (%.1f MB)   amc files: %zu (%.1f MB)\n", bvh.size(), bvh_bytes / 1e6, amc.size(),
              amc_bytes / 1e6);
  std::printf("passes:     %d (best reported), one thread, files preloaded\n", cfg.passes);
  if (bvh.empty()) {
    std::fprintf(stderr, "no BVH files under %s\n", cfg.data.string().c_str());
    return 1;
  }
  std::printf("------------------------------------------------------------------------------\n");

  double t = best_seconds(cfg.passes, [&] {
    std::size_t n = 0;
    for (const Clip& c : bvh) {
      for (const char* p = c.text.data(); (p = static_cast<const char*>(std::memchr(p, '\n', c.text.data() + c.text.size() - p)));) {
        ++n;
        ++p;
      }
    }
    g_sink = n;
  });
  report("newline_scan", t, bvh_bytes, bvh.size(), 0);
  double t_base = best_seconds(cfg.passes, [&] {
    std::size_t n = 0;
    for (const Clip& c : bvh) n += strtod_all_tokens(c.text);
    g_sink = n;
  });
  const double base_mbps = static_cast<double>(bvh_bytes) / 1e6 / t_base;
  report("strtod_tokens", t_base, bvh_bytes, bvh.size(), 0);

  std::vector<Motion> motions(bvh.size());
  bool failed = false;
  t = best_seconds(cfg.passes, [&] {
    for (std::size_t i = 0; i < bvh.size(); ++i) {
      Result<Motion> r = parse_bvh(bvh[i].text, bvh[i].name);
      if (!r.ok()) {
        std::fprintf(stderr, "%s\n", r.status().ToString().c_str());
        failed = true;
        continue;
      }
      motions[i] = std::move(r).value();
    }
  });
  report("parse_bvh", t, bvh_bytes, bvh.size(), base_mbps);

  std::size_t written = 0;
  t = best_seconds(cfg.passes, [&] {
    written = 0;
    for (const Motion& m : motions) {
      Result<std::string> s = write_bvh(m);
      if (s.ok()) written += s->size();
    }
  });
  report("write_bvh", t, written, motions.size(), base_mbps);

  if (!amc.empty()) {
    t = best_seconds(cfg.passes, [&] {
      for (const Clip& c : amc) {
        Result<Motion> r = parse_asf_amc(c.asf_text, c.text, "asf", c.name);
        if (!r.ok()) {
          std::fprintf(stderr, "%s\n", r.status().ToString().c_str());
          failed = true;
        }
      }
    });
    report("parse_asf_amc", t, amc_bytes, amc.size(), 0);
  }
  return failed ? 1 : 0;
}

}  // namespace
}  // namespace mocapdb::io

int main(int argc, char** argv) {
  mocapdb::io::Config cfg;
  const char* env = std::getenv("MOCAPDB_DATA");
  cfg.data = env && *env ? std::filesystem::path(env) : std::filesystem::path("../shared/data");
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    if (a == "--data" && i + 1 < argc) {
      cfg.data = argv[++i];
    } else if (a == "--passes" && i + 1 < argc) {
      cfg.passes = std::max(1, std::atoi(argv[++i]));
    } else {
      std::fprintf(stderr, "usage: bench_io [--data DIR] [--passes N]\n");
      return 2;
    }
  }
  return mocapdb::io::run(cfg);
}
