// bench query, kernel section: the DTW kernel on the database's own
// embedded clips against the plain scalar baseline (engine/distance/dtw.h),
// in the same run, one thread, best of three passes.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <optional>

#include "cli.h"
#include "engine/db/format.h"
#include "engine/db/index_store.h"
#include "engine/db/records.h"
#include "engine/db/tables.h"
#include "engine/distance/dtw.h"
#include "storage/env.h"
#include "storage/keys.h"

namespace mocapdb::cli {

namespace {

double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// The record under `key`, or nullopt when there is none; other errors throw.
std::optional<std::string_view> get_or_absent(const storage::ReadTxn& txn, storage::Table table,
                                              std::string_view key, const std::string& what) {
  auto v = txn.get(table, key);
  if (v.status().IsNotFound()) return std::nullopt;
  return take(std::move(v), what);
}

}  // namespace

void bench_dtw_kernel(const std::string& file, const std::vector<ClipId>& ids) {
  storage::EnvOptions o;
  o.read_only = true;
  o.create_if_missing = false;
  auto env = take(storage::Environment::open(file, o), file);
  auto tables = take(db::Tables::open(*env), file);
  auto txn = take(env->begin_read(), file);
  db::ParamsRec params;
  if (auto p = get_or_absent(txn, tables.meta, db::kMetaParams, "meta/params"))
    params = take(db::decode_params(*p), "meta/params");
  db::StateRec state;
  if (auto s = get_or_absent(txn, tables.meta, db::kMetaState, "meta/state"))
    state = take(db::decode_state(*s), "meta/state");
  const distance::DistanceParams dparams = db::to_distance_params(params);
  // The current model's sequences, as queries use them.
  std::vector<db::FramesRec> seqs;
  for (ClipId id : ids) {
    const std::string what = "embeddings/" + std::to_string(id);
    auto bytes = get_or_absent(txn, tables.embeddings, storage::encode_u64(id), what);
    if (!bytes) continue;
    db::FramesRec e = take(db::decode_embedding(*bytes, what), what);
    if (e.model_version == state.model_version && e.frames > 0) seqs.push_back(std::move(e));
  }
  if (seqs.size() < 2) {
    std::printf("\n[kernel] skipped: fewer than two embedded clips among the queries\n");
    return;
  }
  // Each clip with up to 20 others of the sample (in seeded random order: a
  // spread of lengths and contents); every unordered pair at most once.
  constexpr std::size_t kPairsPerClip = 20;
  const std::size_t span = std::min(kPairsPerClip, (seqs.size() - 1) / 2 > 0 ? (seqs.size() - 1) / 2 : 1);
  std::vector<std::pair<std::size_t, std::size_t>> pairs;
  for (std::size_t i = 0; i < seqs.size(); ++i)
    for (std::size_t t = 1; t <= span; ++t)
      if (seqs.size() > 2 || i == 0) pairs.emplace_back(i, (i + t) % seqs.size());
  auto view = [&](std::size_t i) {
    return distance::SeqView{seqs[i].values.data(), seqs[i].frames, seqs[i].dims};
  };
  const double band = dparams.band;
  std::vector<double> matrix, reference(pairs.size()), kernel(pairs.size());
  uint64_t cells = 0;
  for (const auto& [x, y] : pairs) {
    uint64_t c = 0;
    distance::dtw_reference_full_matrix(view(x), view(y), band, matrix, &c);
    cells += c;
  }
  distance::Workspace ws;
  double best_reference = 1e30, best_kernel = 1e30;
  for (int pass = 0; pass < 3; ++pass) {
    double t0 = now_s();
    for (std::size_t p = 0; p < pairs.size(); ++p)
      reference[p] = distance::dtw_reference_full_matrix(view(pairs[p].first), view(pairs[p].second), band, matrix);
    best_reference = std::min(best_reference, now_s() - t0);
    t0 = now_s();
    for (std::size_t p = 0; p < pairs.size(); ++p)
      kernel[p] = std::sqrt(distance::dtw_squared(view(pairs[p].first), view(pairs[p].second), band,
                                                  distance::kInfinity, nullptr, ws));
    best_kernel = std::min(best_kernel, now_s() - t0);
  }
  double worst_rel = 0;
  for (std::size_t p = 0; p < pairs.size(); ++p)
    worst_rel = std::max(worst_rel, std::abs(kernel[p] - reference[p]) / std::max(reference[p], 1e-30));
  const double ns_ref = best_reference * 1e9 / static_cast<double>(cells);
  const double ns_kernel = best_kernel * 1e9 / static_cast<double>(cells);
  const std::string own = std::string(distance::distance_name(dparams.kind));
  std::printf("\n[kernel] DTW band %.3f%s, %zu pairs of the query clips, %u dims, %.0f band cells per pair, "
              "one thread, best of 3\n",
              band,
              own != "dtw"                ? (" (this database's queries use " + own + ")").c_str()
              : dparams.erp_factor() > 0 ? " (its queries add the ERP term, about as many cells again: not timed here)"
                                          : "",
              pairs.size(),
              seqs.front().dims, static_cast<double>(cells) / static_cast<double>(pairs.size()));
  std::printf("%-40s %8.2f ns/cell   1.00x   (the whole n x m matrix filled, timed per band cell)\n",
              "plain scalar full matrix (baseline)", ns_ref);
  std::printf("%-40s %8.2f ns/cell   %.2fx faster   (largest relative difference %.1e)\n",
              "kernel (two rows, vectorised costs)", ns_kernel, ns_ref / ns_kernel, worst_rel);
}

}  // namespace mocapdb::cli
