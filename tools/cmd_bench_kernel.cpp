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
#include "engine/distance/metric_distances.h"
#include "engine/distance/subsequence.h"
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

// Best of three passes over `pairs` of reference(p) and kernel(p) (each
// returns pair p's distance), in ns per band cell, and the largest relative
// difference between the two.
struct KernelTiming {
  double ns_reference = 0, ns_kernel = 0, worst_relative = 0;
};
template <class Reference, class Kernel>
KernelTiming time_kernels(std::size_t pairs, uint64_t cells, const Reference& reference_fn, const Kernel& kernel_fn) {
  std::vector<double> reference(pairs), kernel(pairs);
  double best_reference = 1e30, best_kernel = 1e30;
  for (int pass = 0; pass < 3; ++pass) {
    double t0 = now_s();
    for (std::size_t p = 0; p < pairs; ++p) reference[p] = reference_fn(p);
    best_reference = std::min(best_reference, now_s() - t0);
    t0 = now_s();
    for (std::size_t p = 0; p < pairs; ++p) kernel[p] = kernel_fn(p);
    best_kernel = std::min(best_kernel, now_s() - t0);
  }
  KernelTiming t;
  for (std::size_t p = 0; p < pairs; ++p)
    t.worst_relative = std::max(t.worst_relative, std::abs(kernel[p] - reference[p]) / std::max(reference[p], 1e-30));
  t.ns_reference = best_reference * 1e9 / static_cast<double>(cells);
  t.ns_kernel = best_kernel * 1e9 / static_cast<double>(cells);
  return t;
}

// The database's distance with its ERP term: the engine's sum (dtw_squared
// keeping its squared costs, erp_banded on them, as the cascade runs it)
// against the two plain scalar full matrices, per band cell of the pair.
template <class View>
void bench_erp_term(const std::vector<std::pair<std::size_t, std::size_t>>& pairs, const View& view,
                    const distance::DistanceParams& dparams, uint64_t cells, double ns_dtw_reference) {
  const double band = dparams.band, factor = dparams.erp_factor();
  std::vector<double> matrix;
  distance::Workspace ws;
  const KernelTiming t = time_kernels(
      pairs.size(), cells,
      [&](std::size_t p) {
        const auto a = view(pairs[p].first), b = view(pairs[p].second);
        return distance::dtw_reference_full_matrix(a, b, band, matrix) +
               factor * distance::erp_banded_reference_full_matrix(a, b, band, matrix);
      },
      [&](std::size_t p) {
        const auto a = view(pairs[p].first), b = view(pairs[p].second);
        float* costs = nullptr;
        const double sq = distance::dtw_squared(a, b, band, distance::kInfinity, nullptr, ws,
                                                distance::CostLayout::kRowMajor, &costs);
        return distance::add_erp_term(a, b, dparams, std::sqrt(sq), distance::kInfinity, ws, costs);
      });
  std::printf("[kernel] the database's distance: DTW + %.4g x ERP in the same band, per band cell of the pair\n",
              factor);
  std::printf("%-40s %8.2f ns/cell   1.00x   (%.2fx the DTW baseline's time)\n",
              "plain scalar full matrices (baseline)", t.ns_reference, t.ns_reference / ns_dtw_reference);
  std::printf("%-40s %8.2f ns/cell   %.2fx faster   (largest relative difference %.1e)\n",
              "kernel (DTW's costs reused by the ERP)", t.ns_kernel, t.ns_reference / t.ns_kernel, t.worst_relative);
}

// The database's distance parameters and the current model's embedded
// sequences of `ids` (as queries use them), read straight from storage.
struct QuerySequences {
  distance::DistanceParams dparams;
  std::vector<db::FramesRec> seqs;
  distance::SeqView view(std::size_t i) const {
    return distance::SeqView{seqs[i].values.data(), seqs[i].frames, seqs[i].dims};
  }
};
QuerySequences load_query_sequences(const std::string& file, const std::vector<ClipId>& ids) {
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
  return QuerySequences{dparams, std::move(seqs)};
}

// Each clip with up to 20 others of the sample (in seeded random order: a
// spread of lengths and contents); every unordered pair at most once.
std::vector<std::pair<std::size_t, std::size_t>> sample_pairs(std::size_t clips) {
  constexpr std::size_t kPairsPerClip = 20;
  const std::size_t span = std::min(kPairsPerClip, (clips - 1) / 2 > 0 ? (clips - 1) / 2 : 1);
  std::vector<std::pair<std::size_t, std::size_t>> pairs;
  for (std::size_t i = 0; i < clips; ++i)
    for (std::size_t t = 1; t <= span; ++t)
      if (clips > 2 || i == 0) pairs.emplace_back(i, (i + t) % clips);
  return pairs;
}

}  // namespace

void bench_dtw_kernel(const std::string& file, const std::vector<ClipId>& ids) {
  const QuerySequences loaded = load_query_sequences(file, ids);
  const distance::DistanceParams& dparams = loaded.dparams;
  const std::vector<db::FramesRec>& seqs = loaded.seqs;
  if (seqs.size() < 2) {
    std::printf("\n[kernel] skipped: fewer than two embedded clips among the queries\n");
    return;
  }
  const auto pairs = sample_pairs(seqs.size());
  auto view = [&](std::size_t i) { return loaded.view(i); };
  const double band = dparams.band;
  std::vector<double> matrix;
  uint64_t cells = 0;
  for (const auto& [x, y] : pairs) {
    uint64_t c = 0;
    distance::dtw_reference_full_matrix(view(x), view(y), band, matrix, &c);
    cells += c;
  }
  distance::Workspace ws;
  const KernelTiming t = time_kernels(
      pairs.size(), cells,
      [&](std::size_t p) {
        return distance::dtw_reference_full_matrix(view(pairs[p].first), view(pairs[p].second), band, matrix);
      },
      [&](std::size_t p) {
        return std::sqrt(distance::dtw_squared(view(pairs[p].first), view(pairs[p].second), band,
                                               distance::kInfinity, nullptr, ws));
      });
  const double ns_ref = t.ns_reference, ns_kernel = t.ns_kernel, worst_rel = t.worst_relative;
  const std::string own = std::string(distance::distance_name(dparams.kind));
  std::printf("\n[kernel] DTW band %.3f%s, %zu pairs of the query clips, %u dims, %.0f band cells per pair, "
              "one thread, best of 3\n",
              band,
              own != "dtw"                ? (" (this database's queries use " + own + ")").c_str()
              : dparams.erp_factor() > 0 ? " (its queries add the ERP term: the sum below)"
                                          : "",
              pairs.size(),
              seqs.front().dims, static_cast<double>(cells) / static_cast<double>(pairs.size()));
  std::printf("%-40s %8.2f ns/cell   1.00x   (the whole n x m matrix filled, timed per band cell)\n",
              "plain scalar full matrix (baseline)", ns_ref);
  std::printf("%-40s %8.2f ns/cell   %.2fx faster   (largest relative difference %.1e)\n",
              "kernel (two rows, vectorised costs)", ns_kernel, ns_ref / ns_kernel, worst_rel);
  if (own == "dtw" && dparams.erp_factor() > 0) bench_erp_term(pairs, view, dparams, cells, ns_ref);
}

void bench_subsequence_kernel(const std::string& file, const std::vector<ClipId>& ids) {
  const QuerySequences loaded = load_query_sequences(file, ids);
  if (loaded.seqs.size() < 2) {
    std::printf("\n[kernel] skipped: fewer than two embedded clips among the queries\n");
    return;
  }
  const auto pairs = sample_pairs(loaded.seqs.size());
  uint64_t cells = 0;
  for (const auto& [x, y] : pairs) cells += uint64_t{loaded.seqs[x].frames} * loaded.seqs[y].frames;
  distance::SubsequenceWorkspace ws;
  std::vector<distance::SubsequenceMatch> out;
  std::size_t same_place = 0;
  for (const auto& [x, y] : pairs) {
    const distance::SubsequenceMatch r = distance::subsequence_reference(loaded.view(x), loaded.view(y));
    distance::subsequence_matches(loaded.view(x), loaded.view(y), distance::kInfinity, 1, false, ws, out);
    same_place += (out.empty() && !(r.distance < distance::kInfinity)) ||
                  (!out.empty() && out[0].begin == r.begin && out[0].end == r.end);
  }
  const KernelTiming t = time_kernels(
      pairs.size(), cells,
      [&](std::size_t p) {
        const double d = distance::subsequence_reference(loaded.view(pairs[p].first), loaded.view(pairs[p].second)).distance;
        return d < distance::kInfinity ? d : 0.0;
      },
      [&](std::size_t p) {
        distance::subsequence_matches(loaded.view(pairs[p].first), loaded.view(pairs[p].second), distance::kInfinity, 1,
                                      false, ws, out);
        return out.empty() ? 0.0 : out[0].distance;
      });
  std::printf("\n[kernel] subsequence DTW, %zu pairs of the query clips (the second as the take), %u dims, %.0f "
              "cells per pair, one thread, best of 3\n",
              pairs.size(), loaded.seqs.front().dims, static_cast<double>(cells) / static_cast<double>(pairs.size()));
  std::printf("%-40s %8.2f ns/cell   1.00x   (full n x m matrices of doubles)\n", "plain scalar full matrix (baseline)",
              t.ns_reference);
  std::printf("%-40s %8.2f ns/cell   %.2fx faster   (largest relative difference %.1e, same match %zu of %zu)\n",
              "kernel (three rows, vectorised costs)", t.ns_kernel, t.ns_reference / t.ns_kernel, t.worst_relative,
              same_place, pairs.size());
}

}  // namespace mocapdb::cli
