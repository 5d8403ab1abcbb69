// mocapdb::Database — the embedded motion-retrieval database.
//
// One database is one file (plus LMDB's "<file>-lock"). Transactions follow
// LMDB: one writer at a time (across threads and processes), any number of
// readers beside it, each reader on a consistent snapshot (MVCC).
//
// Thread-safety: a Database may be shared by threads; every const method may
// run concurrently with each other and with one write. Writes (import, write,
// remove, build) serialise among themselves.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "mocapdb/clip.h"
#include "mocapdb/options.h"
#include "mocapdb/query.h"
#include "mocapdb/status.h"

namespace mocapdb {

class Database;

// The write side of one transaction. Obtained only inside Database::write;
// valid until the callback returns. Not thread-safe (one thread).
class WriteBatch {
 public:
  virtual ~WriteBatch() = default;
  // Reads, maps, embeds (when a model exists) and indexes (when an index
  // exists) one motion file. Returns AlreadyExists for a file whose content
  // is already stored, InvalidArgument ("file:line: problem") for bad input.
  virtual Result<ClipId> insert_file(const std::filesystem::path& file, const ImportOptions& options) = 0;
  // The same for BVH text held in memory (an application that records or
  // generates motion). `name` stands for the file: its stem is the clip
  // name, it is matched by options.tags, and errors read "name:line: problem".
  virtual Result<ClipId> insert_bvh_text(std::string_view text, const std::string& name,
                                         const ImportOptions& options) = 0;
  // Removes the clip from every table, its tags and the index. NotFound if
  // absent. A clip whose record is damaged is removed too (the tag and
  // checksum entries naming it are found by scanning those tables).
  virtual Status remove(ClipId id) = 0;
  // Sets (or with an empty value removes) one tag.
  virtual Status set_tag(ClipId id, const std::string& key, const std::string& value) = 0;
};

struct TableStats {
  std::string name;
  std::uint64_t entries = 0, depth = 0, branch_pages = 0, leaf_pages = 0, overflow_pages = 0, bytes = 0;
};

struct DatabaseStats {
  std::uint32_t format = 0;  // the file's format version (3: every record sealed; docs/FORMAT.md)
  std::uint64_t clips = 0, frames = 0;
  double seconds_of_motion = 0;
  std::uint64_t generation = 0;
  std::uint32_t model_version = 0, index_version = 0;
  std::uint64_t clips_since_index = 0;
  std::string distance;
  double erp_weight = 0, erp_scale = 0;  // DTW's ERP term (BuildOptions::erp_weight); 0 = none
  std::uint64_t file_bytes = 0, map_bytes = 0;
  std::vector<TableStats> tables;
  std::map<std::string, std::map<std::string, std::uint64_t>> tag_counts;  // key -> value -> clips
  // Drift: extension residual distribution over embedded clips.
  double residual_p50 = 0, residual_p95 = 0, residual_max = 0;
  std::string drift_advice;  // empty, or why a retrain is advisable
  // Index shape.
  std::uint32_t references = 0;
  double mean_far_size = 0, mean_near_size = 0;
  double index_slack = 0;
  // Query lengths (frames at the model's rate) mode auto sends to a DTW
  // index; shorter or longer ones go to the exact scan (QueryStats::fallback
  // "query_length"). Not applied under a metric distance.
  std::uint32_t index_query_frames_lo = 0, index_query_frames_hi = 0;
  // Hub reduction: k_r of the stored radii (0 = none), the queries' default
  // weight, and the indexed clips without a radius of their own (inserted
  // since the build: they use the median until the next build).
  std::uint32_t hub_neighbors = 0;
  double hub_weight = 0;
  std::uint64_t clips_without_hub_radius = 0;
  // Set when the search state (embeddings, index) cannot load because a
  // record is damaged: the counts above then come from the clip records
  // and meta/state alone (no distance, drift or index shape), and queries
  // fail naming the record until `salvage` (or `build --retrain`) mends it.
  std::string search_state_problem;
  // Clip records that fail to decode (counted in `clips`, not in frames or
  // tags): `rm ID` removes each, salvage copies the others.
  std::vector<ClipId> damaged_clip_records;
};

struct VerifyReport {
  std::uint64_t records_checked = 0;
  // Records without a seal (written before format 3; see upgrade()). Not a
  // problem: 0 in a format-3 file, where one would be reported as damage.
  std::uint64_t unsealed_records = 0;
  std::uint32_t format = 0;  // the file's format version (docs/FORMAT.md)
  std::vector<std::string> problems;  // "table/key: what is wrong"
  bool ok() const { return problems.empty(); }
};

struct UpgradeOptions {
  std::uint64_t batch_bytes = 64ull << 20;  // record bytes rewritten per write transaction
};

struct UpgradeReport {
  std::uint32_t format_before = 0, format_after = 0;
  std::uint64_t records_sealed = 0;   // rewritten with a seal by this call
  std::uint64_t records_checked = 0;  // records of the sealed tables, each counted once
  std::uint64_t transactions = 0;
  double seconds = 0;
};

struct SalvageOptions {
  // Keep the source's current model and distance parameters when their
  // records are intact: the clips are then embedded with that model (their
  // stored embeddings reused when intact), so the copy answers queries at
  // once (by the exact scan until `build` adds an index). false: the copy
  // has neither (a `build` trains a model).
  bool keep_model = true;
  std::uint64_t batch_bytes = 64ull << 20;  // record bytes written per write transaction
};

struct SalvageReport {
  std::uint32_t source_format = 0;    // 0: the source's format record is damaged (records read as sealed)
  std::uint64_t clips_found = 0;      // clip ids met in the source's clips, motion and features tables
  std::uint64_t clips_salvaged = 0;
  std::uint64_t features_recomputed = 0;  // clips whose features were damaged or at another rate: made from the motion
  std::uint64_t embeddings_reused = 0;    // stored embeddings copied (the others embedded with the kept model)
  std::uint32_t model_version = 0;    // the model kept (0: none; run build)
  struct Lost {
    ClipId id = 0;
    std::string name;     // "" when the clip record itself is damaged
    std::string problem;  // "table/key: what is wrong"
  };
  std::vector<Lost> lost;              // clips not salvaged, by id
  std::vector<std::string> problems;   // damage not of one clip (meta records, a model, a table unreadable past a key)
  // A damaged LMDB meta page (the file would not open): what was wrong, the
  // meta page whose snapshot was read instead and its transaction id (also
  // set for open_damage); also in `problems`, saying whether the newer
  // commit is lost. "" / -1: none.
  std::string meta_damage;
  int meta_page_used = -1;
  std::uint64_t snapshot_txnid = 0;
  // The meta pages hold but the file could not be read as it is (cut short,
  // its newest snapshot's table catalog damaged): why; read as above.
  std::string open_damage;
  // Cut short, and no snapshot whole in what remains: the bytes from the
  // file's end to the snapshot's last page, none of which is read (a clip
  // whose clip or motion record lay there is in `lost`; features and
  // embeddings there are remade). 0: none.
  std::uint64_t bytes_missing = 0;
  double seconds = 0;
};

struct DumpOptions {
  std::string table;   // "" = every table
  bool raw = false;    // hex bytes instead of decoded JSON
};

struct EvalOptions {
  std::string tag = "content";  // relevance = same value of this tag
  // Cross-condition retrieval (e.g. "style"): each query is ranked only
  // against clips whose value of this tag differs from its own (clips
  // without the tag stay, as distractors); relevant = its class's clips so
  // ranked. Queries without the tag are skipped. "" = off.
  std::string across;
  // evaluate() errors: InvalidArgument for k 0, no tag, `across` among the
  // tag's keys, or a tag filter in params (the full ranking could not follow
  // it), params.subsequence with matches_per_clip other than 1;
  // FailedPrecondition without a model, or when no query has a relevant
  // clip (sample draws among those that have one). With params.subsequence
  // every query (and the full ranking behind R-precision and mAP) is a
  // subsequence query: the clips ranked by their best match (a relevant
  // clip shorter than half the query has none: it counts as not found).
  std::size_t k = 10;
  double range = -1;            // > 0: also evaluate a range query of this radius
  std::size_t sample = 0;       // 0 = every clip; else a seeded sample of queries
  std::uint64_t seed = 1;
  QueryParams params;
  // Held-out queries instead of leave-one-out: these files (never stored)
  // are the queries, each answered as `query FILE` answers it (parsed,
  // mapped, embedded through the model's out-of-sample extension) and
  // labelled by query_import.tags as an import would label it; relevant =
  // every stored clip of its class (with `across`: of another value). A file
  // that cannot be read, mapped or embedded is reported in
  // EvalReport::failures; one without the tag (or the `across` tag), or
  // with no relevant stored clip (with `across`: none of another value), in
  // skipped_queries. Files are read and scored one at a time (memory does
  // not grow with their number); `sample` takes them in a seeded order
  // until that many were scored (skipped_queries and failures then count
  // the files visited). Times are the searches', as for stored clips
  // (reading and embedding a file excluded). Every file failing is an
  // InvalidArgument naming the first failure. The stored clips need not
  // have been imported with the same rules, only carry the same tag.
  std::vector<std::filesystem::path> query_files;
  ImportOptions query_import;  // its tags, asf and mapping_file apply to query_files; the rest is ignored
  // When not null and set (by any thread): evaluate() returns Cancelled
  // before its next query. Owned by the caller.
  const std::atomic<bool>* cancel = nullptr;
};

struct EvalClassScores {
  std::size_t queries = 0;
  double precision_at_1 = 0, precision_at_k = 0, r_precision = 0, mean_average_precision = 0, recall_at_k = 0;
  double range_precision = 0, range_recall = 0;
};

// A query whose first answer (on the chosen path) is not of its class.
struct EvalMiss {
  QueryInput query;          // the stored clip (id) or the held-out file
  std::string query_class;   // its value of the tag ("a/b" for "a,b")
  ClipId answer = 0;         // the first answer
  std::string answer_name;
  std::string answer_class;  // "" when the answer has no value of the tag
  double distance = 0;
};

struct EvalReport {
  EvalClassScores overall;
  EvalClassScores overall_large_classes;  // queries with >= k relevant clips (class's others; with across, of other values)
  std::map<std::string, EvalClassScores> per_class;
  double mean_query_seconds = 0, p95_query_seconds = 0;
  double mean_distances_computed = 0;
  // Recall of the chosen path against the exact scan (same k), when the path
  // is not exact: fraction of exact top-k ids also returned.
  double recall_vs_exact = 1.0;
  std::string path;            // the chosen path (of the queries that did not fall back)
  // Mode auto: k-NN queries the exact scan answered although the index
  // could have (QueryStats::fallback: a query length the slack was not
  // calibrated on, `across`'s exclusion keeping under half of the clips,
  // or a failed check of the index's answers); the --range pass's are not
  // counted.
  std::size_t fallbacks = 0;
  // The k-NN hub reduction weight the queries used (QueryStats::hub_weight);
  // the full ranking behind R-precision and mAP ranks by the same score.
  double hub_weight = 0;
  // EvalOptions::query_files only: files not evaluated for want of a class
  // or a relevant stored clip, and files that failed (file, "file:line: problem").
  std::size_t skipped_queries = 0;
  std::vector<ImportReport::Failure> failures;
  // Every query whose first answer is of another class (or that had no
  // answer: answer 0, distance +inf), in query order.
  std::vector<EvalMiss> misses;
};

// A clip file as import would read it, without a database: the ClipInfo
// fields that come from the file (name, source, format, fps, frames, joints,
// checksum, convention, height_m, joint_map, tags; no id or embedding) and,
// in canonical_joint_name's order, the names of the source joints mapped
// onto the canonical ones (a mapping file's values: `mocapdb map --json`).
// Uses options.asf, options.mapping_file and options.tags (info.tags) as
// import does; ignores the rest. Features at the default options (no
// model: no embedding). Errors: as import reports the file (InvalidArgument
// "file:line: problem", the skeleton it cannot map, NotFound, IOError).
// Thread-safe.
struct FileCheck {
  ClipInfo info;
  std::vector<std::string> mapped_joints;
};
[[nodiscard]] Result<FileCheck> check_clip_file(const std::filesystem::path& file, const ImportOptions& options = {});

// Writes the new database file `dest` from the clips of `source` that are
// intact, for a file verify() finds damaged: a clip is kept when its clip
// record (name, source, tags, joint map) and its motion decode, pass their
// seals and agree (what verify checks); a damaged or missing features record
// is recomputed from the motion. Clips keep their ids, names, tags and
// import times; the tags come from the sealed clip record (the tags table is
// rebuilt). The source's model and parameters are kept as
// SalvageOptions::keep_model says; the index is not copied (run `build` on
// the copy). Reads `source` in one read-only snapshot and never writes it
// (it must not be open in this process: Busy). A source whose LMDB meta
// page is damaged is read through a copy with its meta pages rebuilt from
// the other (LMDB's previous commit when the damaged one was the newer),
// written beside `dest` (DEST.snapshot-PID-N) and removed after (it takes
// the source's size). The copy is written under a private name beside
// `dest` (DEST.salvage-PID-N, created exclusively) and renamed when
// complete, never over a file that appeared meanwhile, so a failed salvage
// leaves no file and concurrent salvages never share one. Damage is reported, not returned: Lost entries
// name each clip left out and why. Errors: AlreadyExists (dest exists),
// NotFound (source, or dest's folder), Corruption when the source's tables
// cannot be opened at all, what writing the copy returns. Thread-safe.
[[nodiscard]] Result<SalvageReport> salvage_database(const std::filesystem::path& source,
                                                     const std::filesystem::path& dest,
                                                     const SalvageOptions& options = {});

class Database {
 public:
  // Opens (or, with create_if_missing, creates) the database file. One
  // Database per file per process: share it between threads (a second open
  // of the same file in one process is Busy, through a symbolic link too).
  // Writers of other processes are waited for (LMDB's writer lock), never
  // refused.
  // Errors: NotFound (no file and !create_if_missing), NotSupported (format
  // version this build cannot read), Corruption, IOError (a loop of
  // symbolic links too), Busy, InvalidArgument (map sizes; a malformed
  // MOCAPDB_FAULT), ResourceExhausted (no reader slot left),
  // FailedPrecondition (a writing open of a file with a second hard link:
  // LMDB's lock is per name).
  [[nodiscard]] static Result<std::unique_ptr<Database>> open(const std::filesystem::path& file,
                                                              const Options& options);
  // Destroy only after every call on every thread has returned (there is no
  // separate close: the destructor closes the file).
  virtual ~Database() = default;

  // Imports files (folders are expanded by the caller, see tools/). Parsing
  // runs on `jobs` threads outside any transaction; writing is one
  // transaction per batch, or one for everything when strict. `progress`
  // runs on the calling thread once per batch, after its files were parsed
  // and before they are written, holding no lock (it may call const
  // methods). Not strict: a bad file is skipped and reported, the others
  // land; an error of a later batch returns that error, the earlier
  // batches staying committed. Strict: the first bad file (a duplicate
  // too: AlreadyExists) fails the whole import, nothing written. Errors
  // besides: FailedPrecondition (read-only open), Corruption (a damaged
  // search state, until rm, build or salvage), a bad manifest, mapping or ASF
  // (InvalidArgument / NotFound naming it), ResourceExhausted, Cancelled
  // (ImportOptions::cancel). When `partial` is not null it receives the
  // report whatever import returns: after an error, the ids committed,
  // the failures and duplicates so far and the files not written; on
  // success, the report returned. Owned by the caller.
  virtual Result<ImportReport> import(std::span<const std::filesystem::path> files,
                                      const ImportOptions& options, const ProgressFn& progress = {},
                                      ImportReport* partial = nullptr) = 0;

  // All or nothing: `fn`'s changes commit together, or not at all when it
  // returns non-OK. `fn` may be run more than once (the map grows and the
  // transaction is retried), so it must have no effects outside `batch`
  // (reset what it records at its start). A batch call refused for its
  // input (a bad file or tag: InvalidArgument; a duplicate file:
  // AlreadyExists; a missing clip: NotFound) wrote nothing, so fn may go
  // on; after any other failure fn must return an error (the call may have
  // written part of its changes). Inside fn, const methods
  // see the snapshot before this transaction, and another write (import,
  // remove, build, write) on this thread is FailedPrecondition. A commit
  // whose fn changed nothing still counts as a write (a new generation).
  virtual Status write(const std::function<Status(WriteBatch& batch)>& fn) = 0;
  virtual Status remove(ClipId id) = 0;

  virtual Result<ClipInfo> clip(ClipId id) const = 0;
  // Clips having all the given tags (all clips for an empty filter), by id.
  // A clip record that fails to decode fails the call (Corruption naming
  // it), unless `damaged` is not null: its id is appended there instead and
  // the other clips are listed (whatever the filter: its tags are unknown).
  // `rm ID` removes such a clip; salvage copies the others.
  virtual Result<std::vector<ClipInfo>> clips(const std::map<std::string, std::string>& tag_filter = {},
                                              std::vector<ClipId>* damaged = nullptr) const = 0;
  // BVH text reproducing the stored hierarchy and channel values.
  virtual Result<std::string> export_bvh(ClipId id) const = 0;
  // The source joints the 16 canonical joints were mapped from at import, by
  // name, in ClipInfo::joint_map's order; empty for a clip imported by a
  // build that did not store its map. Errors: NotFound (no such clip),
  // Corruption (its motion missing or damaged, or a map that does not fit it).
  virtual Result<std::vector<std::string>> mapped_joints(ClipId id) const = 0;

  // Trains the embedding model (if none or options.retrain), embeds every
  // clip, and builds the reference index — in one write transaction that
  // readers never see half done. The work runs on a snapshot, outside the
  // writer's lock: a commit meanwhile that changes only tags lets the build
  // land after it (a discriminant model learnt the snapshot's tags); one
  // that imports or removes clips, or another build, makes it start again
  // from a new snapshot, at most 3 times in all (then Aborted).
  virtual Result<BuildReport> build(const BuildOptions& options) = 0;

  // k nearest neighbours / all clips within eps. Errors: FailedPrecondition
  // (no model yet: run build; a stored query clip without an embedding;
  // mode dri without an index; a hub weight without hub radii),
  // NotFound (no such stored clip), InvalidArgument (k = 0, a negative or
  // non-finite eps, an unknown mode, a query file the readers refuse),
  // NotSupported (a query file of an unknown type), ResourceExhausted,
  // Corruption (a damaged record the query needs). A query whose id is set
  // is the stored clip; its file is then ignored.
  //
  // Every read call holds a snapshot while it runs: a write in this process
  // that must grow the map waits for the read calls running, and read calls
  // started meanwhile wait behind it. Do not block a read call's callback
  // (dump's line) on another thread's read call.
  virtual Result<QueryResult> knn(const QueryInput& query, std::size_t k, const QueryParams& params) const = 0;
  virtual Result<QueryResult> range(const QueryInput& query, double eps, const QueryParams& params) const = 0;

  virtual Result<DatabaseStats> stats() const = 0;
  virtual Result<VerifyReport> verify() const = 0;
  // One JSON object per record: {"table":..,"key":..,"value":..}.
  virtual Status dump(const DumpOptions& options, const std::function<void(std::string_view)>& line) const = 0;
  virtual Result<EvalReport> evaluate(const EvalOptions& options) const = 0;

  // Writes the database as of one read snapshot to the new file `dest`
  // without its free pages (the space of removed clips and superseded
  // models or indexes is given back), fsynced with its directory; the copy
  // is a complete database. This database is not changed; readers and
  // writers may go on meanwhile (a write after the snapshot is not in the
  // copy), except that a write in this process that must grow the map
  // waits for the copy to finish, and queries started meanwhile wait behind
  // it. To compact in place, copy, then replace the file while nothing has
  // it open. The copy is written as "<dest>.partial-PID-N" (a new name each
  // time) and renamed to dest only when whole: a failed or interrupted copy
  // leaves nothing under dest (a crash leaves the partial file). The B-tree pages are checked first (Corruption);
  // records are copied as stored, so a damaged record's seal still fails in
  // the copy (verify either file to see).
  // Errors: AlreadyExists if dest exists (any file, link or directory;
  // nothing is written), NotFound if its directory does not exist,
  // ResourceExhausted (disk full), IOError.
  virtual Status copy_compacted(const std::filesystem::path& dest) const = 0;

  // Brings a file written by older builds (format 1 or 2) to the current
  // format: after a clean verify() (else FailedPrecondition, nothing
  // written), every record without a seal is rewritten sealed, in write
  // transactions of about options.batch_bytes each; a last transaction
  // seals what was written unsealed meanwhile and marks the file format 3,
  // from which a value without a seal is damage (older builds refuse the
  // file from then on: none may have it open meanwhile). A failure or a
  // crash midway leaves a readable file of the old format with part of its
  // records sealed: run it again to finish. Readers may query throughout;
  // this and every other Database of this build seal their writes from
  // their next write transaction on (each reads the format under the
  // writer's lock). A file already at format 3 is only checked: Corruption
  // naming the first value without a valid seal, nothing written.
  // FailedPrecondition on a read-only Database. A write by anyone during the
  // batches makes the last transaction rescan every table under the writer's
  // lock (imports wait for it).
  virtual Result<UpgradeReport> upgrade(const UpgradeOptions& options) = 0;
};

}  // namespace mocapdb
