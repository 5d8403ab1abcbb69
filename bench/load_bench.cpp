// bench_load: what loading a database's sequences costs, and whether storing
// each clip's LB_Keogh envelope on disk would beat computing it at load.
//
//   bench_load DB [--passes N]
//
// One read transaction over every embedding record of DB, best of N passes
// each, with the allocating forms of what a load does (decode_embedding and
// summarize; the load itself decodes and summarizes into reused buffers,
// docs/INDEX.md):
//   decode     decode_embedding: checksum, zstd, copy (the baseline: a
//              stored envelope cannot be read for less than its own decode)
//   summarize  distance::summarize at the database's band: the envelope and
//              the ERP sums, what load computes per clip (a stored envelope
//              would save the envelope part only)
//   stored     decode_array of the upper and lower envelope arrays encoded as
//              a stored field would be (zstd level 1 as the embeddings, bound
//              to the clip key): the least a stored envelope costs, before
//              its LMDB page reads
// plus the bytes the envelopes would add to the file. Stored wins only if
// `stored` is below `summarize`.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "engine/db/format.h"
#include "engine/db/index_store.h"
#include "engine/db/records.h"
#include "engine/db/tables.h"
#include "engine/distance/distance.h"
#include "storage/blob.h"
#include "storage/env.h"
#include "storage/keys.h"

namespace mocapdb::db {
namespace {

double now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

[[noreturn]] void fail(const Status& s) {
  std::fprintf(stderr, "bench_load: %s\n", s.ToString().c_str());
  std::exit(1);
}

template <class T>
T take(Result<T> r) {
  if (!r.ok()) fail(r.status());
  return std::move(r).value();
}

struct Stored {
  std::string key;    // the clip key (blob checksums are bound to it)
  std::string bytes;  // the embedding record as stored
};

int run(const std::string& file, int passes) {
  storage::EnvOptions o;
  o.read_only = true;
  o.create_if_missing = false;
  auto env = take(storage::Environment::open(file, o));
  auto tables = take(Tables::open(*env));
  auto txn = take(env->begin_read());
  ParamsRec params;
  if (auto p = txn.get(tables.meta, kMetaParams); p.ok()) params = take(decode_params(*p));
  const distance::DistanceParams dparams = to_distance_params(params);

  // The current model's records (load skips the others), copied out of the
  // map so that every pass reads warm memory alike.
  std::uint32_t current = 0;
  auto c = txn.cursor(tables.embeddings);
  for (bool ok = c.first(); ok; ok = c.next())
    current = std::max(current, take(peek_embedding(c.value(), "embeddings")).model_version);
  if (!c.status().ok()) fail(c.status());
  std::vector<Stored> records;
  for (bool ok = c.first(); ok; ok = c.next()) {
    const FramesRec header = take(peek_embedding(c.value(), "embeddings"));
    if (header.model_version == current && header.frames > 0)
      records.push_back({std::string(c.key()), std::string(c.value())});
  }
  if (!c.status().ok()) fail(c.status());
  if (records.empty()) fail(Status::InvalidArgument(file + ": no embeddings (build first)"));

  std::vector<FramesRec> decoded(records.size());
  std::vector<std::string> stored_upper(records.size()), stored_lower(records.size());
  std::size_t embedding_bytes = 0, envelope_bytes = 0, frames = 0;
  std::uint32_t dims = 0;
  for (std::size_t i = 0; i < records.size(); ++i) {
    decoded[i] = take(decode_embedding(records[i].bytes, "embeddings"));
    const FramesRec& e = decoded[i];
    const distance::SeqSummary sum = distance::summarize({e.values.data(), e.frames, e.dims}, dparams);
    stored_upper[i] = storage::encode_array(std::span<const float>(sum.upper), 1, records[i].key);
    stored_lower[i] = storage::encode_array(std::span<const float>(sum.lower), 1, records[i].key);
    embedding_bytes += records[i].bytes.size();
    envelope_bytes += stored_upper[i].size() + stored_lower[i].size();
    frames += e.frames;
    dims = e.dims;
  }

  double best_decode = 1e30, best_summarize = 1e30, best_stored = 1e30;
  double checksum = 0;  // keeps the work observable
  std::vector<float> upper, lower;
  for (int pass = 0; pass < passes; ++pass) {
    double t0 = now();
    for (const Stored& r : records) checksum += take(decode_embedding(r.bytes, "embeddings")).values[0];
    best_decode = std::min(best_decode, now() - t0);
    t0 = now();
    for (const FramesRec& e : decoded) {
      const distance::SeqSummary sum = distance::summarize({e.values.data(), e.frames, e.dims}, dparams);
      checksum += sum.upper[0];
    }
    best_summarize = std::min(best_summarize, now() - t0);
    t0 = now();
    for (std::size_t i = 0; i < records.size(); ++i) {
      const std::uint64_t bound = static_cast<std::uint64_t>(decoded[i].frames) * decoded[i].dims;
      if (Status s = storage::decode_array(stored_upper[i], bound, upper, "upper", records[i].key); !s.ok()) fail(s);
      if (Status s = storage::decode_array(stored_lower[i], bound, lower, "lower", records[i].key); !s.ok()) fail(s);
      checksum += upper[0] - lower[0];
    }
    best_stored = std::min(best_stored, now() - t0);
  }

  std::printf("bench load: %s, %zu clips, %zu frames x %u dims, distance %s, band %.3f, best of %d passes "
              "(checksum %.3g)\n",
              file.c_str(), records.size(), frames, dims, std::string(distance::distance_name(dparams.kind)).c_str(),
              dparams.band, passes, checksum);
  std::printf("%-38s %10s %12s %10s\n", "stage", "seconds", "ns/value", "x decode");
  const double values = static_cast<double>(frames) * dims;
  auto line = [&](const char* name, double s) {
    std::printf("%-38s %10.4f %12.2f %9.2fx\n", name, s, s / values * 1e9, s / best_decode);
  };
  line("decode embeddings (baseline)", best_decode);
  line("summarize (envelope + sums, at load)", best_summarize);
  line("decode stored envelopes", best_stored);
  std::printf("embeddings %.1f MB on disk; stored envelopes would add %.1f MB (%.2fx); "
              "stored envelopes / summarize time %.2fx: %s\n",
              embedding_bytes / 1e6, envelope_bytes / 1e6, static_cast<double>(envelope_bytes) / embedding_bytes,
              best_stored / best_summarize, best_stored < best_summarize ? "storing would pay" : "computing wins");
  return 0;
}

}  // namespace
}  // namespace mocapdb::db

int main(int argc, char** argv) {
  std::string file;
  int passes = 3;
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--passes") == 0 && i + 1 < argc) {
      passes = std::max(1, std::atoi(argv[++i]));
    } else if (argv[i][0] != '-' && file.empty()) {
      file = argv[i];
    } else {
      std::fprintf(stderr, "usage: bench_load DB [--passes N]\n");
      return 2;
    }
  }
  if (file.empty()) {
    std::fprintf(stderr, "usage: bench_load DB [--passes N]\n");
    return 2;
  }
  return mocapdb::db::run(file, passes);
}
