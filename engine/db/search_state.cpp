#include <algorithm>
#include <cmath>
#include <functional>

#include "engine/db/format.h"
#include "engine/db/index_store.h"
#include "engine/db/round_workers.h"
#include "storage/keys.h"
#include "storage/seal.h"

namespace mocapdb::db {

namespace {

Status load_params(const storage::ReadTxn& txn, const Tables& t, ParamsRec& out) {
  auto p = txn.get(t.meta, kMetaParams);
  if (p.ok()) {
    auto params = decode_params(*p);
    if (!params.ok()) return params.status();
    out = *params;
    return Status::OK();
  }
  return p.status().IsNotFound() ? Status::OK() : p.status();
}

// One entry of a table keyed by clip id, in key order: the id, and the key
// and value as stored (seal included). Views into the read snapshot, valid
// while the transaction lives, so that the load's workers can decode them
// (a transaction and its cursors stay on the caller's thread).
struct StoredEntry {
  ClipId id;
  std::string_view key, stored;
};

// Every entry of `table`, its seal left for the decoding worker to check
// (unseal_entry: the check a sealed cursor makes). On an error (a bad key,
// a cursor error) `out` keeps the entries before it: a sequential pass
// would have decoded those first, so their errors are reported first.
Status collect_entries(const storage::ReadTxn& txn, const storage::Table& table, std::vector<StoredEntry>& out) {
  // Sized up front by the table's entry count. A hint only, capped: the
  // count is read from the file (LMDB's page), and a damaged one must not
  // turn into a huge allocation; past the cap the vector grows as usual.
  auto entries = txn.entries(table);
  if (!entries.ok()) return entries.status();
  out.reserve(static_cast<std::size_t>(std::min<std::uint64_t>(*entries, std::uint64_t{1} << 20)));
  auto c = txn.cursor(table.with_seal(storage::SealMode::kNone));
  for (bool ok = c.first(); ok; ok = c.next()) {
    auto id = storage::decode_u64(c.key());
    if (!id.ok()) return Status::Corruption(std::string(table.name()) + ": bad key");
    out.push_back({*id, c.key(), c.value()});
  }
  return c.status();
}

Result<std::string_view> unseal_entry(const StoredEntry& e, const storage::Table& table) {
  auto u = storage::unseal(e.key, e.stored, table.seal(), table.name());
  if (!u.ok()) return u.status();
  return u->payload;
}

// A table's entries [begin, end), decoded by one worker; status is its
// first failure (the chunk stops there).
struct Chunk {
  std::size_t begin = 0, end = 0;
  Status status;
};

// One chunk per worker (one with none), each at least min_entries_per_chunk
// entries: an embedding chunk's sequences then fill one block of several
// huge pages (smaller chunks measured more page faults, not less time).
template <typename C>
std::vector<C> plan_chunks(std::size_t entries, const RoundWorkers* workers, std::size_t min_entries_per_chunk) {
  const std::size_t threads = workers ? workers->size() : 1;
  const std::size_t n =
      std::max<std::size_t>(1, std::min(threads, entries / std::max<std::size_t>(1, min_entries_per_chunk)));
  std::vector<C> chunks(n);
  for (std::size_t c = 0; c < n; ++c) {
    chunks[c].begin = entries * c / n;
    chunks[c].end = entries * (c + 1) / n;
  }
  return chunks;
}

// fn(item, worker) for every item in [0, count): on the workers when there
// are several, else in order on this thread (worker 0).
void run_items(RoundWorkers* workers, std::size_t count, const std::function<void(std::size_t, std::size_t)>& fn) {
  if (workers && workers->size() > 1 && count > 1) {
    workers->run(count, fn);
    return;
  }
  for (std::size_t i = 0; i < count; ++i) fn(i, 0);
}

struct ClipChunk : Chunk {
  std::vector<ClipInfo> infos;  // entries begin.. in order
};

void decode_clip_chunk(const std::vector<StoredEntry>& entries, const storage::Table& table, ClipChunk& chunk) {
  chunk.infos.reserve(chunk.end - chunk.begin);
  for (std::size_t i = chunk.begin; i < chunk.end; ++i) {
    auto payload = unseal_entry(entries[i], table);
    if (!payload.ok()) {
      chunk.status = payload.status();
      return;
    }
    auto info = decode_clip(*payload, "clips/" + std::to_string(entries[i].id));
    if (!info.ok()) {
      chunk.status = info.status();
      return;
    }
    chunk.infos.push_back(std::move(info).value());
  }
}

// The decoded records into s.clips (their ids, ascending, into `ids` when
// given). The first failure in key order, as a sequential pass reports it.
Status merge_clip_chunks(const std::vector<StoredEntry>& entries, std::vector<ClipChunk>& chunks, SearchState& s,
                         std::vector<ClipId>* ids) {
  s.clips.reserve(entries.size());
  if (ids) ids->reserve(entries.size());
  for (ClipChunk& chunk : chunks) {
    MOCAPDB_RETURN_IF_ERROR(chunk.status);
    for (std::size_t i = chunk.begin; i < chunk.end; ++i) {
      s.clips.emplace(entries[i].id, std::move(chunk.infos[i - chunk.begin]));
      if (ids) ids->push_back(entries[i].id);
    }
  }
  return Status::OK();
}

// Every clip record; `ids` (optional) gets their ids in ascending order.
Status load_clips(const storage::ReadTxn& txn, const Tables& t, SearchState& s, std::vector<ClipId>* ids,
                  RoundWorkers* workers, std::size_t min_entries_per_chunk) {
  std::vector<StoredEntry> entries;
  const Status read = collect_entries(txn, t.clips, entries);
  auto chunks = plan_chunks<ClipChunk>(entries.size(), workers, min_entries_per_chunk);
  run_items(workers, chunks.size(),
            [&](std::size_t item, std::size_t) { decode_clip_chunk(entries, t.clips, chunks[item]); });
  MOCAPDB_RETURN_IF_ERROR(merge_clip_chunks(entries, chunks, s, ids));
  return read;
}

// Buffers one loop over embedding records reuses for every record.
struct EmbeddingScratch {
  FramesRec record;
  std::vector<std::uint64_t> aligned;
  distance::Workspace workspace;
  std::string context;
};

// What the clip record learns from its embedding (ClipInfo's fields).
struct EmbeddedFields {
  ClipId id;
  std::uint32_t model_version, frames, trim_begin;
  float residual_mean;
};

// Checks clip `id`'s embedding record and appends it to `seqs` (skipped
// when it belongs to another model version; verify reports those), its
// envelope computed into the set's block; `added` gets what the clip
// record is to learn from it.
Status add_embedding(const SearchState& s, ClipId id, std::string_view bytes, const distance::DistanceParams& dparams,
                     EmbeddingScratch& scratch, distance::SequenceSet& seqs, std::vector<EmbeddedFields>& added) {
  std::string& context = scratch.context;
  context.assign("embeddings/").append(std::to_string(id));
  FramesRec& e = scratch.record;
  MOCAPDB_RETURN_IF_ERROR(decode_embedding_into(bytes, context, e, scratch.aligned));
  if (e.model_version != s.state.model_version) return Status::OK();
  if (e.dims != s.model->dims()) return Status::Corruption(context + ": dims disagree with the model");
  if (id >= s.state.next_clip_id || id >= SearchState::kNoSeq)
    return Status::Corruption(context + ": clip id beyond the next id " + std::to_string(s.state.next_clip_id));
  distance::SeqView view{e.values.data(), e.frames, e.dims};
  MOCAPDB_RETURN_IF_ERROR(seqs.checked_add_summarizing(id, view, dparams, scratch.workspace).WithContext(context));
  added.push_back({id, e.model_version, e.frames, e.trim_begin, e.residual_mean});
  return Status::OK();
}

// A sequence of s.seqs (at `pos`) for clip `a.id`: the clip record learns
// its embedding's fields, seq_by_id its position.
void note_embedded(SearchState& s, const EmbeddedFields& a, std::uint32_t pos) {
  auto it = s.clips.find(a.id);
  if (it != s.clips.end()) {
    it->second.model_version = a.model_version;
    it->second.embedded_frames = a.frames;
    it->second.residual_mean = a.residual_mean;
    it->second.trim_begin = a.trim_begin;
  }
  if (s.seq_by_id.size() <= a.id) s.seq_by_id.resize(a.id + 1, SearchState::kNoSeq);
  s.seq_by_id[a.id] = pos;
}

struct EmbeddingChunk : Chunk {
  distance::SequenceSet seqs{1};
  std::vector<EmbeddedFields> added;  // one per sequence of seqs
};

// Floats of the room a load reserves in one go for its sequences, all
// chunks together (1 GiB): beyond it the sets grow by blocks as usual. The
// frame counts it is sized by are read before the records are checked, so
// a damaged one must not turn into a huge reservation.
constexpr std::size_t kMaxReservedFloats = std::size_t{1} << 28;

// `chunks`: how many share kMaxReservedFloats.
void decode_embedding_chunk(const SearchState& s, const std::vector<StoredEntry>& entries, const storage::Table& table,
                            const distance::DistanceParams& dparams, std::size_t chunks, EmbeddingScratch& scratch,
                            EmbeddingChunk& chunk) {
  const std::uint32_t dims = s.model->dims();
  chunk.seqs = distance::SequenceSet(dims);
  // First the seals and the frame counts (record headers only), so that
  // the chunk's sequences go into one block sized for them: one huge-page
  // region instead of a chain of doubling blocks, whose small ones fault in
  // 4 KiB pages (each fault costs microseconds, most of a small load).
  std::vector<std::string_view> payloads;
  payloads.reserve(chunk.end - chunk.begin);
  Status unsealed;
  std::size_t frames = 0;
  for (std::size_t i = chunk.begin; i < chunk.end; ++i) {
    auto payload = unseal_entry(entries[i], table);
    if (!payload.ok()) {
      unsealed = payload.status();  // reported after the records before it
      break;
    }
    payloads.push_back(*payload);
    FramesRec& head = scratch.record;
    if (peek_embedding_into(*payload, {}, head, scratch.aligned).ok() && head.model_version == s.state.model_version &&
        head.dims == dims)
      frames += head.frames;
  }
  const std::size_t cap = kMaxReservedFloats / std::max<std::size_t>(1, chunks) / (3 * static_cast<std::size_t>(dims));
  chunk.seqs.reserve(payloads.size(), std::min(frames, cap));
  chunk.added.reserve(payloads.size());
  for (std::size_t i = 0; i < payloads.size(); ++i) {
    chunk.status = add_embedding(s, entries[chunk.begin + i].id, payloads[i], dparams, scratch, chunk.seqs, chunk.added);
    if (!chunk.status.ok()) return;
  }
  chunk.status = unsealed;
}

// The chunks' sequences into s.seqs (empty before), in key order: the first
// chunk's set becomes s.seqs, the others' blocks are shared into it (add_shared: no
// copy of frames or envelopes). The first failure in key order.
Status merge_embedding_chunks(std::vector<EmbeddingChunk>& chunks, SearchState& s) {
  for (std::size_t c = 0; c < chunks.size(); ++c) {
    EmbeddingChunk& chunk = chunks[c];
    MOCAPDB_RETURN_IF_ERROR(chunk.status);
    for (std::size_t i = 0; i < chunk.added.size(); ++i)
      note_embedded(s, chunk.added[i], static_cast<std::uint32_t>(s.seqs.size() + i));
    if (c == 0) {
      s.seqs = std::move(chunk.seqs);
    } else {
      for (std::size_t i = 0; i < chunk.seqs.size(); ++i) s.seqs.add_shared(chunk.seqs, i);
    }
  }
  return Status::OK();
}

bool same_params(const ParamsRec& a, const ParamsRec& b) {
  return a.distance == b.distance && a.band == b.band && a.twed_nu == b.twed_nu && a.twed_lambda == b.twed_lambda &&
         a.euclidean_length == b.euclidean_length && a.erp_weight == b.erp_weight && a.erp_scale == b.erp_scale;
}

}  // namespace

namespace {

// The index rows' LB_Kim frames and ERP sums, in row order, from the
// state's sequences.
distance::EndpointTable make_endpoint_table(const SearchState& s, const index::DriIndex& dri) {
  using distance::EndpointTable;
  EndpointTable table(s.seqs.dims(), /*with_sums=*/true);
  const std::size_t blocks = (dri.rows.size() + EndpointTable::kLanes - 1) / EndpointTable::kLanes;
  table.frames.reserve(dri.rows.size());
  table.norms.reserve(dri.rows.size());
  table.values.reserve(blocks * EndpointTable::kLanes * EndpointTable::kSlots * s.seqs.dims());
  table.sums.reserve(blocks * EndpointTable::kLanes * s.seqs.dims());
  for (const index::ClipRow& row : dri.rows) {
    const std::uint32_t pos = s.seq_of(row.clip);
    if (pos == SearchState::kNoSeq)
      table.append_missing();
    else
      table.append(s.seqs.view(pos), s.seqs.frame_sum(pos), s.seqs.norm_sum(pos));
  }
  return table;
}

// Every sequence's hub radius by its position in s.seqs (the exact scan's
// hub reduction); a sequence without an index row gets the fill.
std::vector<float> make_hub_by_seq(const SearchState& s, const index::DriIndex& dri, const index::RefColumns& cols) {
  std::vector<float> hub(s.seqs.size(), dri.hub_fill);
  for (std::size_t i = 0; i < dri.rows.size(); ++i) {
    const std::uint32_t pos = s.seq_of(dri.rows[i].clip);
    if (pos != SearchState::kNoSeq) hub[pos] = cols.hub[i];
  }
  return hub;
}

// IndexState::query_frames_lo / hi from the sequences of the index's rows.
void set_query_frames_range(const SearchState& s, IndexState& idx) {
  std::vector<std::uint32_t> frames;
  frames.reserve(idx.dri.rows.size());
  for (const index::ClipRow& row : idx.dri.rows) {
    const std::uint32_t pos = s.seq_of(row.clip);
    if (pos != SearchState::kNoSeq) frames.push_back(s.seqs.view(pos).frames);
  }
  const auto range = query_frames_range(std::move(frames));
  idx.query_frames_lo = range.first;
  idx.query_frames_hi = range.second;
}

}  // namespace

const SearchState::TagPostings& SearchState::tag_postings() const {
  std::call_once(tag_postings_once_, [this] {
    TagPostings p;
    p.known.assign(seqs.size(), 0);
    for (std::size_t i = 0; i < seqs.size(); ++i) {
      const auto it = clips.find(seqs.id(i));
      if (it == clips.end()) continue;
      p.known[i] = 1;
      for (const auto& [key, value] : it->second.tags) p.by_tag[key][value].push_back(static_cast<std::uint32_t>(i));
    }
    tag_postings_ = std::move(p);
  });
  return tag_postings_;
}

std::vector<std::uint8_t> SearchState::tag_mask(const std::map<std::string, std::string>& keep,
                                                const std::vector<std::pair<std::string, std::string>>& drop) const {
  const TagPostings& p = tag_postings();
  static const std::vector<std::uint32_t> kNone;
  const auto positions = [&p](const std::string& key, const std::string& value) -> const std::vector<std::uint32_t>& {
    const auto k = p.by_tag.find(key);
    if (k == p.by_tag.end()) return kNone;
    const auto v = k->second.find(value);
    return v == k->second.end() ? kNone : v->second;
  };
  std::vector<std::uint8_t> mask;
  if (keep.empty()) {
    mask = p.known;
  } else {
    // Positions counted once per kept tag (a map: each key once): eligible
    // when every one of them counted it.
    std::vector<std::uint32_t> count(seqs.size(), 0);
    for (const auto& [key, value] : keep)
      for (std::uint32_t i : positions(key, value)) ++count[i];
    mask.assign(seqs.size(), 0);
    for (std::size_t i = 0; i < mask.size(); ++i) mask[i] = count[i] == keep.size();
  }
  for (const auto& [key, value] : drop)
    for (std::uint32_t i : positions(key, value)) mask[i] = 0;
  return mask;
}

Result<std::shared_ptr<const SearchState>> load_search_state(const storage::ReadTxn& txn, const Tables& t,
                                                             const StateRec& state,
                                                             std::shared_ptr<const EmbeddingModel> model,
                                                             RoundWorkers* workers,
                                                             std::size_t min_entries_per_chunk) {
  auto s = std::make_shared<SearchState>();
  s->state = state;
  s->model = std::move(model);
  // The helpers start while this thread reads the tables' entries.
  if (workers) workers->start_helpers();
  MOCAPDB_RETURN_IF_ERROR(load_params(txn, t, s->params));
  // Both tables' entries are read here, decoded on the workers (the
  // embeddings' chunks first: they are the larger share), merged in key order.
  // Errors in the order a sequential pass meets them: clip records, the
  // clip table's own (a bad key: the embeddings are then not read),
  // embedding records, the embedding table's own.
  std::vector<StoredEntry> clip_entries, embedding_entries;
  const Status clips_read = collect_entries(txn, t.clips, clip_entries);
  Status embeddings_read;
  if (s->model && clips_read.ok()) embeddings_read = collect_entries(txn, t.embeddings, embedding_entries);
  auto clip_chunks = plan_chunks<ClipChunk>(clip_entries.size(), workers, min_entries_per_chunk);
  std::vector<EmbeddingChunk> embedding_chunks;
  if (s->model)
    embedding_chunks = plan_chunks<EmbeddingChunk>(embedding_entries.size(), workers, min_entries_per_chunk);
  const distance::DistanceParams dparams = to_distance_params(s->params);
  std::vector<EmbeddingScratch> scratch(workers ? workers->size() : 1);
  run_items(workers, embedding_chunks.size() + clip_chunks.size(), [&](std::size_t item, std::size_t worker) {
    if (item < embedding_chunks.size())
      decode_embedding_chunk(*s, embedding_entries, t.embeddings, dparams, embedding_chunks.size(), scratch[worker],
                             embedding_chunks[item]);
    else
      decode_clip_chunk(clip_entries, t.clips, clip_chunks[item - embedding_chunks.size()]);
  });
  MOCAPDB_RETURN_IF_ERROR(merge_clip_chunks(clip_entries, clip_chunks, *s, nullptr));
  MOCAPDB_RETURN_IF_ERROR(clips_read);
  if (!s->model) return std::shared_ptr<const SearchState>(std::move(s));
  MOCAPDB_RETURN_IF_ERROR(merge_embedding_chunks(embedding_chunks, *s));
  MOCAPDB_RETURN_IF_ERROR(embeddings_read);
  if (state.index_version != 0) {
    IndexState idx;
    Status rows = load_index_rows(txn, t, idx);
    // The state names an index: its header missing is damage (build rebuilds it).
    if (rows.IsNotFound()) return Status::Corruption("index v" + std::to_string(state.index_version) + ": " + rows.message());
    MOCAPDB_RETURN_IF_ERROR(rows);
    if (idx.model_version == state.model_version) {
      derive_sets(idx.dri);
      idx.columns = index::make_ref_columns(idx.dri);
      idx.endpoints = make_endpoint_table(*s, idx.dri);
      idx.hub_by_seq = make_hub_by_seq(*s, idx.dri, idx.columns);
      set_query_frames_range(*s, idx);
      s->index = std::move(idx);
    }
  }
  return std::shared_ptr<const SearchState>(std::move(s));
}

namespace {

// The index part of a refresh: rows of clips `old` had are reused (a row is
// written once per index version and never rewritten), new ones are read,
// FAR/NEAR sets are recomputed from the rows and mu +- omega (the invariant
// verify checks against the stored sets).
Status refresh_index(const storage::ReadTxn& txn, const Tables& t, const IndexState& old,
                     const std::vector<ClipId>& ids, SearchState& s) {
  IndexState idx;
  MOCAPDB_RETURN_IF_ERROR(load_index_header(txn, t, idx));
  if (idx.version != old.version || idx.model_version != old.model_version)
    return Status::Aborted("index changed: full reload");
  const std::size_t m = idx.dri.references.size();
  idx.dri.rows.reserve(ids.size());
  for (ClipId id : ids) {
    if (const index::ClipRow* row = index::find_row(old.dri, id)) {
      idx.dri.rows.push_back(*row);
      continue;
    }
    auto v = txn.get(t.refdist, storage::encode_u64(id));
    if (v.status().IsNotFound()) continue;
    if (!v.ok()) return v.status();
    index::ClipRow row;
    row.clip = id;
    std::uint32_t version = 0;
    MOCAPDB_RETURN_IF_ERROR(decode_refrow(*v, m, "refdist/" + std::to_string(id), &version, row));
    if (version == idx.version) idx.dri.rows.push_back(std::move(row));
  }
  derive_sets(idx.dri);
  idx.columns = index::make_ref_columns(idx.dri);
  idx.endpoints = make_endpoint_table(s, idx.dri);
  idx.hub_by_seq = make_hub_by_seq(s, idx.dri, idx.columns);
  set_query_frames_range(s, idx);
  s.index = std::move(idx);
  return Status::OK();
}

}  // namespace

Result<std::shared_ptr<const SearchState>> refresh_search_state(const storage::ReadTxn& txn, const Tables& t,
                                                                const SearchState& old, const StateRec& state,
                                                                RoundWorkers* workers,
                                                                std::size_t min_entries_per_chunk) {
  if (!old.model || old.state.model_version != state.model_version ||
      old.state.index_version != state.index_version || old.state.embedding_epoch != state.embedding_epoch)
    return Status::Aborted("model, index or embeddings changed: full reload");
  // Each derivation adds a block for the new clips; after this many, a full
  // load compacts them (and drops the frames of removed clips still held).
  constexpr std::uint32_t kMaxDerivations = 64;
  if (old.derivations >= kMaxDerivations) return Status::Aborted("compacting: full reload");
  auto s = std::make_shared<SearchState>();
  s->state = state;
  s->model = old.model;
  s->derived = true;
  s->derivations = old.derivations + 1;
  MOCAPDB_RETURN_IF_ERROR(load_params(txn, t, s->params));
  if (!same_params(s->params, old.params)) return Status::Aborted("parameters changed: full reload");
  std::vector<ClipId> ids;
  MOCAPDB_RETURN_IF_ERROR(load_clips(txn, t, *s, &ids, workers, min_entries_per_chunk));
  const distance::DistanceParams dparams = to_distance_params(s->params);
  s->seqs = distance::SequenceSet(s->model->dims());
  s->seqs.reserve(ids.size(), 0);
  EmbeddingScratch scratch;
  std::vector<EmbeddedFields> added;
  for (ClipId id : ids) {
    const std::uint32_t pos = old.seq_of(id);
    if (pos == SearchState::kNoSeq) {  // new (or not embedded before): read it
      auto e = txn.get(t.embeddings, storage::encode_u64(id));
      if (e.status().IsNotFound()) continue;
      if (!e.ok()) return e.status();
      added.clear();
      MOCAPDB_RETURN_IF_ERROR(add_embedding(*s, id, *e, dparams, scratch, s->seqs, added));
      if (!added.empty()) note_embedded(*s, added.front(), static_cast<std::uint32_t>(s->seqs.size() - 1));
      continue;
    }
    // An embedding is written once per model version (deterministic), so
    // the old snapshot's sequence is this one's: shared, not copied.
    const auto was = old.clips.find(id);
    if (auto it = s->clips.find(id); it != s->clips.end() && was != old.clips.end()) {
      it->second.model_version = was->second.model_version;
      it->second.embedded_frames = was->second.embedded_frames;
      it->second.residual_mean = was->second.residual_mean;
      it->second.trim_begin = was->second.trim_begin;
    }
    if (s->seq_by_id.size() <= id) s->seq_by_id.resize(id + 1, SearchState::kNoSeq);
    s->seq_by_id[id] = static_cast<std::uint32_t>(s->seqs.size());
    s->seqs.add_shared(old.seqs, pos);
  }
  if (old.index) MOCAPDB_RETURN_IF_ERROR(refresh_index(txn, t, *old.index, ids, *s));
  return std::shared_ptr<const SearchState>(std::move(s));
}

std::pair<std::uint32_t, std::uint32_t> query_frames_range(std::vector<std::uint32_t> frames) {
  if (frames.empty()) return {0, 0xFFFFFFFFu};
  // Nearest rank: the smallest length with at least a share q of the clips
  // at or below it (so on up to 99 clips the 99th percentile is the longest).
  const auto at = [&](double q) {
    const std::size_t rank = static_cast<std::size_t>(std::ceil(q * static_cast<double>(frames.size())));
    const std::size_t i = std::max<std::size_t>(rank, 1) - 1;
    std::nth_element(frames.begin(), frames.begin() + static_cast<std::ptrdiff_t>(i), frames.end());
    return frames[i];
  };
  // Half the 1st percentile below: a short query's path sums grow with the
  // stored clip's length, as the calibration queries' do, and measured
  // 0.98-0.99 recall down to there; a long one's grow with its own length
  // (docs/INDEX.md, session 16).
  return {at(0.01) / 2, at(0.99)};
}

}  // namespace mocapdb::db
