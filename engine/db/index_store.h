// Persistence of the double-reference index (index::DriIndex) in LMDB:
//   index/"current"  IndexRecord: parameters, references (mu, omega, benefit,
//                    active), sample queries with their reference distances
//   refdist/<clip>   RefRowRecord: the clip's M reference distances and M_s
//   far/<ref>, near/<ref>  DUPSORT sets of clip ids (written with every row
//                    and checked by verify; queries derive them from the rows)
//   refseq/<ref>     the reference's embedded sequence (kept while in use,
//                    even after its clip is removed)
// and the in-memory search state the query paths run on.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <optional>
#include <unordered_map>
#include <utility>
#include <vector>

#include "engine/db/embedding_model.h"
#include "engine/db/records.h"
#include "engine/db/tables.h"
#include "engine/distance/distance.h"
#include "engine/distance/lower_bounds.h"
#include "engine/distance/sequence_set.h"
#include "engine/index/dri_query.h"
#include "mocapdb/clip.h"
#include "mocapdb/query.h"
#include "storage/txn.h"

namespace mocapdb::db {

class RoundWorkers;

struct RefSeq {
  ClipId clip = 0;
  std::uint32_t frames = 0, dims = 0;
  std::vector<float> values;
  distance::SeqView view() const { return {values.data(), frames, dims}; }
};

// The index without per-clip data (what an insert needs), or with it (what
// a query needs, rows/far/near filled).
struct IndexState {
  std::uint32_t version = 0, model_version = 0;
  distance::DistanceKind kind = distance::DistanceKind::kDtw;
  distance::DistanceParams dparams;
  index::DriIndex dri;
  index::RefColumns columns;  // make_ref_columns(dri), for queries (load/refresh_search_state)
  // LB_Kim's frames of every row's sequence, in row order (load/refresh_search_state).
  distance::EndpointTable endpoints;
  // Hub radius of every sequence of the search state, by its position in
  // SearchState::seqs (the exact scan's hub reduction; load/refresh_search_state).
  std::vector<float> hub_by_seq;
  // query_frames_range of the indexed clips' lengths (load and
  // refresh_search_state: the rows at that snapshot, clips inserted since
  // the build included): about the lengths of the queries the slack was
  // calibrated on (stored clips). Mode auto scans DTW queries outside.
  std::uint32_t query_frames_lo = 0, query_frames_hi = 0xFFFFFFFFu;
  std::vector<RefSeq> refs;
  std::uint64_t build_clip_count = 0;
  std::int64_t built_unix = 0;
};

// Half the 1st and the 99th percentile (nearest rank) of `frames`, the
// clips' lengths; {0, UINT32_MAX} when there are none.
std::pair<std::uint32_t, std::uint32_t> query_frames_range(std::vector<std::uint32_t> frames);

std::string encode_index_record(const IndexState& s);
Status decode_index_record(std::string_view bytes, IndexState& out);
std::string encode_refrow(std::uint32_t index_version, const index::ClipRow& row);
// references == 0: do not check the row's width (dump).
Status decode_refrow(std::string_view bytes, std::size_t references, std::string_view context,
                     std::uint32_t* index_version, index::ClipRow& row);
std::string encode_refseq(const RefSeq& r);
Status decode_refseq(std::string_view bytes, std::string_view context, RefSeq& out);

// Loads index/"current" and every refseq. NotFound when there is no index.
Status load_index_header(const storage::ReadTxn& txn, const Tables& t, IndexState& out);
// Also loads every refdist row of the current index version into out.dri.rows.
Status load_index_rows(const storage::ReadTxn& txn, const Tables& t, IndexState& out);
// The stored FAR/NEAR sets into out.dri.far / near (REQUIRES: the header
// loaded). Read by verify only, which checks each row's membership
// against them; queries use derive_sets.
Status load_index_sets(const storage::ReadTxn& txn, const Tables& t, IndexState& out);
// load_index_rows, then load_index_sets.
Status load_index_full(const storage::ReadTxn& txn, const Tables& t, IndexState& out);
// dri.far / dri.near from the rows (in row order, ascending clip id) and
// the references' mu +- omega: the invariant every stored set keeps. What a
// search state queries with: the rows are sealed records, the DUPSORT sets
// are not, and at 50 000 clips they hold 1.3 million entries to read.
void derive_sets(index::DriIndex& dri);
// Replaces the whole stored index by `s` (rows/far/near from s.dri).
Status write_index(storage::WriteTxn& txn, const Tables& t, const IndexState& s);
// Adds one clip (row + FAR/NEAR membership) / removes it.
Status index_insert_row(storage::WriteTxn& txn, const Tables& t, const IndexState& s, const index::ClipRow& row);
Status index_remove_row(storage::WriteTxn& txn, const Tables& t, IndexState& s, ClipId clip);

// The in-memory state every query runs on, built from one read snapshot and
// cached by its generation.
struct SearchState {
  StateRec state;
  ParamsRec params;
  std::shared_ptr<const EmbeddingModel> model;
  distance::SequenceSet seqs{1};                    // every embedded clip (current model)
  // id -> index in seqs, flat (ids are dense: assigned in order, never
  // reused) so that the per-candidate lookup in queries is one load.
  std::vector<std::uint32_t> seq_by_id;
  static constexpr std::uint32_t kNoSeq = 0xFFFFFFFFu;
  // Index in seqs of clip `id`, or kNoSeq when it has no current embedding.
  std::uint32_t seq_of(ClipId id) const { return id < seq_by_id.size() ? seq_by_id[id] : kNoSeq; }
  std::unordered_map<ClipId, ClipInfo> clips;       // every clip (names, tags)
  std::optional<IndexState> index;                  // when an index of the current model exists
  bool derived = false;                             // made by refresh_search_state (stats, tests)
  std::uint32_t derivations = 0;                    // refreshes since the last full load

  // 1 for every position in seqs whose clip carries every tag of `keep`
  // and none of `drop` (a clip without a record: 0). From postings built on
  // the first call (thread-safe: std::call_once), so a filter costs a pass
  // over the positions that carry its tags, not a clip-record lookup per
  // clip (at 50 000 clips that lookup was ~4.5 ms per query).
  std::vector<std::uint8_t> tag_mask(const std::map<std::string, std::string>& keep,
                                     const std::vector<std::pair<std::string, std::string>>& drop) const;

 private:
  struct TagPostings {
    std::vector<std::uint8_t> known;  // by position in seqs: the clip has a record
    // key -> value -> positions in seqs, ascending.
    std::unordered_map<std::string, std::unordered_map<std::string, std::vector<std::uint32_t>>> by_tag;
  };
  const TagPostings& tag_postings() const;
  mutable std::once_flag tag_postings_once_;
  mutable TagPostings tag_postings_;
};

// The search state of the snapshot `txn` reads. With `workers` (more than
// one), the clip and embedding records are decoded on them, a contiguous
// range of keys each (the transaction stays on the caller's thread; the
// workers read the snapshot's pages while it waits); the result, and the
// error reported for damage (what a pass in key order meets first: clip
// records, a bad key of the clip table, embedding records, a bad key of the
// embedding table), are those of a load on one thread. A table of fewer
// than 2 x min_entries_per_chunk entries is decoded on one worker (handing
// a chunk to a helper costs tens of microseconds, 256 records a millisecond
// or more; tests pass 1).
inline constexpr std::size_t kLoadMinEntriesPerChunk = 256;
Result<std::shared_ptr<const SearchState>> load_search_state(
    const storage::ReadTxn& txn, const Tables& t, const StateRec& state, std::shared_ptr<const EmbeddingModel> model,
    RoundWorkers* workers = nullptr, std::size_t min_entries_per_chunk = kLoadMinEntriesPerChunk);

// The state of a newer (or older) snapshot derived from `old`: clip records
// are re-read (tags change), sequences of clips `old` holds are shared
// (SequenceSet::add_shared) and their index rows copied, others read: no
// decoding and no envelope computation for the clips that did not change.
// Aborted when the model, the index version, the embedding epoch (a build
// rewrote the embeddings), or the distance parameters differ, or after 64
// derivations (a full load compacts the blocks; the caller then loads in
// full); other errors
// as load_search_state. The result equals load_search_state's for the
// snapshot (tested), given a database that verifies clean. `workers`
// decode the clip records as in load_search_state.
Result<std::shared_ptr<const SearchState>> refresh_search_state(
    const storage::ReadTxn& txn, const Tables& t, const SearchState& old, const StateRec& state,
    RoundWorkers* workers = nullptr, std::size_t min_entries_per_chunk = kLoadMinEntriesPerChunk);

distance::DistanceParams to_distance_params(const ParamsRec& p, double band_override = -1);
// The distance of a query (or eval) under `q`'s overrides of the stored
// params: its distance name, band and erp_weight. InvalidArgument for an
// unknown name, a band above 1, a negative or non-finite weight, or a
// weight > 0 on a database that has measured no ERP scale.
Result<distance::DistanceParams> query_distance_params(const ParamsRec& stored, const QueryParams& q);

}  // namespace mocapdb::db
