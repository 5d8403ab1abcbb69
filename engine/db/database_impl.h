// The Database implementation: the facade over storage/, the pipeline
// (io -> skeleton -> features -> embed) and the search paths (distance/,
// index/). Internal; the API is mocapdb/database.h.
#pragma once

#include <atomic>
#include <memory>
#include <mutex>
#include <new>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "engine/db/embedding_model.h"
#include "engine/db/index_store.h"
#include "engine/db/records.h"
#include "engine/db/round_workers.h"
#include "engine/db/tables.h"
#include "engine/db/tag_rules.h"
#include "engine/io/motion.h"
#include "engine/skeleton/canonical.h"
#include "mocapdb/database.h"
#include "storage/env.h"

namespace mocapdb::db {

// One parsed, mapped, featurised (and possibly embedded) input file, ready
// to be written. Built outside any transaction, on worker threads.
struct PreparedClip {
  std::filesystem::path path;
  ClipInfo info;
  std::uint8_t format = 0;
  io::Motion motion;
  FramesRec features;
  std::optional<Embedded> embedded;
  std::uint32_t embedded_with = 0;  // model version of `embedded` (0 = none)
  std::uint64_t bytes = 0;
  // Salvage: the id and import time to store the clip under (0: a new id
  // and now, as import does).
  ClipId keep_id = 0;
  std::int64_t keep_imported_unix = 0;
};

// A caller's cancel flag (ImportOptions, BuildOptions, EvalOptions::cancel) is set.
inline bool cancel_requested(const std::atomic<bool>* flag) {
  return flag && flag->load(std::memory_order_relaxed);
}

struct PrepareContext {
  TagRulesCompiled tags;
  std::optional<skeleton::UserMapping> mapping;
  std::optional<std::filesystem::path> asf;
  features::FeatureOptions features;
  std::shared_ptr<const EmbeddingModel> model;  // null before the first build
};
Result<PrepareContext> make_prepare_context(const ImportOptions& options, double fps,
                                            std::shared_ptr<const EmbeddingModel> model);
// Reads, checksums, maps and featurises one file (and embeds it when the
// context has a model). Errors carry "file:line: problem".
Result<PreparedClip> prepare_clip(const std::filesystem::path& file, const PrepareContext& ctx);
// The same for BVH text held in memory; `name` is the source in errors and
// tags (its stem is the clip name). Errors carry "name:line: problem".
Result<PreparedClip> prepare_bvh_text(std::string_view text, const std::string& name, const PrepareContext& ctx);
// The joints a stored clip's features are computed from: the mapping stored
// at import, or for a clip imported before it was stored, the mapping
// recomputed as import maps, accepted only when the clip's convention
// results again (FailedPrecondition naming it and `features_fps` otherwise).
Result<skeleton::JointMapping> stored_mapping(const ClipInfo& info, const io::Motion& motion, double features_fps);
// A stored clip's features recomputed from its motion under `options` (a
// build at another frame rate; salvage of a damaged features record);
// stored_fps: the rate its stored features were made at, for the error.
Result<FramesRec> features_from_motion(const ClipInfo& info, const io::Motion& motion,
                                       const features::FeatureOptions& options, double stored_fps);
// The least format a file holding this model and these params must be
// marked (engine/db/format.h): 0 when format 1 reads them.
std::uint32_t format_needed(const EmbeddingModel& model, const ParamsRec& params);
// 64-bit FNV-1a of the bytes (content identity for re-import detection; not
// a security hash).
std::uint64_t content_hash(std::string_view bytes, std::uint64_t seed = 1469598103934665603ull);

// A failed allocation in the engine's own work is a status, never an
// exception through the public API (a worker thread's reaches the caller's
// thread through run_worker_threads or RoundWorkers first).
template <typename F>
auto out_of_memory_is_status(std::string_view what, F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const std::bad_alloc&) {
    return Status::ResourceExhausted(std::string(what) + ": out of memory");
  }
}

class DatabaseImpl final : public Database {
 public:
  static Result<std::unique_ptr<Database>> open_impl(const std::filesystem::path& file, const Options& options);

  Result<ImportReport> import(std::span<const std::filesystem::path> files, const ImportOptions& options,
                              const ProgressFn& progress, ImportReport* partial) override;
  Status write(const std::function<Status(WriteBatch& batch)>& fn) override;
  Status remove(ClipId id) override;
  Result<ClipInfo> clip(ClipId id) const override;
  Result<std::vector<ClipInfo>> clips(const std::map<std::string, std::string>& tag_filter,
                                      std::vector<ClipId>* damaged) const override;
  // clips() in `txn`'s snapshot (damaged: as clips() takes it).
  Result<std::vector<ClipInfo>> clips_in(const storage::ReadTxn& txn,
                                         const std::map<std::string, std::string>& filter,
                                         std::vector<ClipId>* damaged = nullptr) const;
  Result<std::string> export_bvh(ClipId id) const override;
  Result<std::vector<std::string>> mapped_joints(ClipId id) const override;
  Result<BuildReport> build(const BuildOptions& options) override;
  Result<BuildReport> build_once(const BuildOptions& options);  // one snapshot, one commit attempt
  // Fills `report` as it goes (it holds what was done when an error
  // returns); `unwritten_from`: the first file of the batches not yet
  // written (the files before it are stored, duplicates or failed).
  Status import_files(std::span<const std::filesystem::path> files, const ImportOptions& options,
                      const ProgressFn& progress, ImportReport& report, std::size_t& unwritten_from);
  Result<VerifyReport> verify_all() const;
  Result<EvalReport> evaluate_all(const EvalOptions& options) const;
  Result<QueryResult> knn(const QueryInput& query, std::size_t k, const QueryParams& params) const override;
  Result<QueryResult> range(const QueryInput& query, double eps, const QueryParams& params) const override;
  Result<DatabaseStats> stats() const override;
  Result<VerifyReport> verify() const override;
  Status copy_compacted(const std::filesystem::path& dest) const override { return env_->copy_compact(dest); }
  Result<UpgradeReport> upgrade(const UpgradeOptions& options) override;
  Status dump(const DumpOptions& options, const std::function<void(std::string_view)>& line) const override;
  Result<EvalReport> evaluate(const EvalOptions& options) const override;

  // --- internals shared by the implementation files ---
  // Inside a write transaction: stores one prepared clip everywhere (clip,
  // motion, features, tags, checksum; embedding when a model exists; index
  // row and FAR/NEAR sets when an index exists). AlreadyExists for a
  // duplicate checksum.
  Status insert_prepared(storage::WriteTxn& txn, StateRec& state, const PreparedClip& clip, ClipId* id);
  // The tag and checksum entries naming a clip key, for a clip whose record
  // is too damaged to name them (a scan of both tables).
  Status remove_references_to(storage::WriteTxn& txn, const std::string& key);
  Status remove_in(storage::WriteTxn& txn, StateRec& state, ClipId id);
  Status set_tag_in(storage::WriteTxn& txn, ClipId id, const std::string& key, const std::string& value);
  // The model of `version` (cached; decoded once).
  Result<std::shared_ptr<const EmbeddingModel>> model(const storage::ReadTxn& txn, std::uint32_t version) const;
  // The in-memory search state for the txn's snapshot (cached per generation).
  Result<std::shared_ptr<const SearchState>> search_state(const storage::ReadTxn& txn) const;
  // write() plus the state record: fn gets the state, changes are committed with generation+1.
  Status write_with_state(const std::function<Status(storage::WriteTxn&, StateRec&)>& fn);
  int threads() const;
  // Workers for one query (QueryWorkerPool: threads kept between queries).
  QueryWorkerPool::Lease query_workers(int threads) const { return query_workers_.acquire(threads); }
  const Tables& tables() const { return t(); }
  storage::Environment& env() const { return *env_; }

 private:
  DatabaseImpl() = default;
  Status init_or_check(bool read_only);
  // A query file already embedded by the caller (eval's held-out files):
  // run_query uses it instead of reading QueryInput::file again.
  struct EmbeddedQuery {
    distance::SeqView seq;
    double residual = 0;
  };
  Result<QueryResult> run_query(const QueryInput& query, std::size_t k, double eps, const QueryParams& params,
                                const EmbeddedQuery* embedded = nullptr) const;
  // The subsequence path of run_query (QueryParams::subsequence): fills
  // result's hits and counts.
  Status subsequence_search(const SearchState& st, distance::SeqView qv, std::size_t k, double eps,
                            const distance::DistanceParams& dp, const QueryParams& params,
                            const std::vector<std::uint8_t>& mask, ClipId exclude, int threads,
                            QueryResult& result) const;
  Result<QueryResult> run_query_or_status(const QueryInput& query, std::size_t k, double eps,
                                          const QueryParams& params, const EmbeddedQuery* embedded = nullptr) const;
  Status import_batch(std::vector<PreparedClip>& prepared, ImportReport& report, bool strict);

  // The table handles as the file's format says: t_accept_ (format 1-2:
  // written as older builds write them), t_require_ (format 3: sealed).
  // sealed_since_ is the first LMDB transaction id known to see format 3
  // (UINT64_MAX: none yet); it only goes down: at open from the format it
  // reads, in every write transaction (follow_format: another handle or
  // process may have upgraded the file), after upgrade() marks it.
  // t(txn): the set for that snapshot (one taken before the upgrade's
  // commit still holds unsealed values); t(): for write transactions, after
  // follow_format.
  const Tables& t(const storage::ReadTxn& txn) const {
    return txn.snapshot_id() >= sealed_since_.load(std::memory_order_acquire) ? t_require_ : t_accept_;
  }
  const Tables& t() const {
    return sealed_since_.load(std::memory_order_acquire) != kNotSealed ? t_require_ : t_accept_;
  }
  // Inside a write transaction: follows the file's format before any put.
  Status follow_format(const storage::ReadTxn& txn);
  void sealed_from(std::uint64_t txn_id) const;  // lowers sealed_since_ to txn_id (what any snapshot showed)

  std::unique_ptr<storage::Environment> env_;
  static constexpr std::uint64_t kNotSealed = UINT64_MAX;
  Tables t_accept_, t_require_;
  mutable std::atomic<std::uint64_t> sealed_since_{kNotSealed};
  Options options_;
  std::mutex write_mu_;
  mutable std::mutex cache_mu_;
  mutable std::shared_ptr<const SearchState> search_cache_;
  mutable std::shared_ptr<const EmbeddingModel> model_cache_;
  // Last member: destroyed first, joining idle helpers while the rest is intact.
  mutable QueryWorkerPool query_workers_;
};

}  // namespace mocapdb::db
