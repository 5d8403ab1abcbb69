#include <algorithm>
#include <cmath>

#include "engine/db/format.h"
#include "engine/db/index_store.h"
#include "storage/keys.h"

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

// Every clip record; `ids` (optional) gets their ids in ascending order.
Status load_clips(const storage::ReadTxn& txn, const Tables& t, SearchState& s, std::vector<ClipId>* ids) {
  // Sized up front by the table's entry count instead of by rehashes. A
  // hint only, capped: the count is read from the file (LMDB's page), and
  // a damaged one must not turn into a huge allocation; past the cap the
  // map grows as it would without it.
  auto entries = txn.entries(t.clips);
  if (!entries.ok()) return entries.status();
  const auto expected = static_cast<std::size_t>(std::min<std::uint64_t>(*entries, std::uint64_t{1} << 20));
  s.clips.reserve(expected);
  if (ids) ids->reserve(expected);
  auto c = txn.cursor(t.clips);
  for (bool ok = c.first(); ok; ok = c.next()) {
    auto id = storage::decode_u64(c.key());
    if (!id.ok()) return Status::Corruption("clips: bad key");
    MOCAPDB_RETURN_IF_ERROR(c.value_status());
    auto info = decode_clip(c.value(), "clips/" + std::to_string(*id));
    if (!info.ok()) return info.status();
    s.clips.emplace(*id, std::move(info).value());
    if (ids) ids->push_back(*id);
  }
  return c.status();
}

// Buffers one loop over embedding records reuses for every record.
struct EmbeddingScratch {
  FramesRec record;
  std::vector<std::uint64_t> aligned;
  distance::Workspace workspace;
  std::string context;
};

// Adds clip `id`'s embedding record to s.seqs (skipped when it belongs to
// another model version; verify reports those), its envelope computed into
// the set's block.
Status add_embedding(SearchState& s, ClipId id, std::string_view bytes, const distance::DistanceParams& dparams,
                     EmbeddingScratch& scratch) {
  std::string& context = scratch.context;
  context.assign("embeddings/").append(std::to_string(id));
  FramesRec& e = scratch.record;
  MOCAPDB_RETURN_IF_ERROR(decode_embedding_into(bytes, context, e, scratch.aligned));
  if (e.model_version != s.state.model_version) return Status::OK();
  if (e.dims != s.model->dims()) return Status::Corruption(context + ": dims disagree with the model");
  auto it = s.clips.find(id);
  if (it != s.clips.end()) {
    it->second.model_version = e.model_version;
    it->second.embedded_frames = e.frames;
    it->second.residual_mean = e.residual_mean;
    it->second.trim_begin = e.trim_begin;
  }
  distance::SeqView view{e.values.data(), e.frames, e.dims};
  if (id >= s.state.next_clip_id || id >= SearchState::kNoSeq)
    return Status::Corruption(context + ": clip id beyond the next id " + std::to_string(s.state.next_clip_id));
  if (s.seq_by_id.size() <= id) s.seq_by_id.resize(id + 1, SearchState::kNoSeq);
  s.seq_by_id[id] = static_cast<std::uint32_t>(s.seqs.size());
  return s.seqs.checked_add_summarizing(id, view, dparams, scratch.workspace).WithContext(context);
}

bool same_params(const ParamsRec& a, const ParamsRec& b) {
  return a.distance == b.distance && a.band == b.band && a.twed_nu == b.twed_nu && a.twed_lambda == b.twed_lambda &&
         a.euclidean_length == b.euclidean_length && a.erp_weight == b.erp_weight && a.erp_scale == b.erp_scale;
}

}  // namespace

namespace {

// The index rows' LB_Kim frames, in row order, from the state's sequences.
distance::EndpointTable make_endpoint_table(const SearchState& s, const index::DriIndex& dri) {
  distance::EndpointTable table(s.seqs.dims());
  table.frames.reserve(dri.rows.size());
  table.values.reserve(dri.rows.size() * distance::EndpointTable::kSlots * s.seqs.dims());
  for (const index::ClipRow& row : dri.rows) {
    const std::uint32_t pos = s.seq_of(row.clip);
    if (pos == SearchState::kNoSeq)
      table.append_missing();
    else
      table.append(s.seqs.view(pos));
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
                                                             std::shared_ptr<const EmbeddingModel> model) {
  auto s = std::make_shared<SearchState>();
  s->state = state;
  s->model = std::move(model);
  MOCAPDB_RETURN_IF_ERROR(load_params(txn, t, s->params));
  MOCAPDB_RETURN_IF_ERROR(load_clips(txn, t, *s, nullptr));
  if (!s->model) return std::shared_ptr<const SearchState>(std::move(s));
  const distance::DistanceParams dparams = to_distance_params(s->params);
  s->seqs = distance::SequenceSet(s->model->dims());
  auto c = txn.cursor(t.embeddings);
  EmbeddingScratch scratch;
  for (bool ok = c.first(); ok; ok = c.next()) {
    auto id = storage::decode_u64(c.key());
    if (!id.ok()) return Status::Corruption("embeddings: bad key");
    MOCAPDB_RETURN_IF_ERROR(c.value_status());
    MOCAPDB_RETURN_IF_ERROR(add_embedding(*s, *id, c.value(), dparams, scratch));
  }
  MOCAPDB_RETURN_IF_ERROR(c.status());
  if (state.index_version != 0) {
    IndexState idx;
    MOCAPDB_RETURN_IF_ERROR(load_index_full(txn, t, idx));
    if (idx.model_version == state.model_version) {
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
  idx.dri.far.assign(m, {});
  idx.dri.near.assign(m, {});
  for (const index::ClipRow& row : idx.dri.rows) {
    for (std::size_t j = 0; j < m; ++j) {
      if (index::in_far(idx.dri.references[j], row.ref_dist[j])) idx.dri.far[j].push_back(row.clip);
      if (index::in_near(idx.dri.references[j], row.ref_dist[j])) idx.dri.near[j].push_back(row.clip);
    }
  }
  idx.columns = index::make_ref_columns(idx.dri);
  idx.endpoints = make_endpoint_table(s, idx.dri);
  idx.hub_by_seq = make_hub_by_seq(s, idx.dri, idx.columns);
  set_query_frames_range(s, idx);
  s.index = std::move(idx);
  return Status::OK();
}

}  // namespace

Result<std::shared_ptr<const SearchState>> refresh_search_state(const storage::ReadTxn& txn, const Tables& t,
                                                                const SearchState& old, const StateRec& state) {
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
  MOCAPDB_RETURN_IF_ERROR(load_clips(txn, t, *s, &ids));
  const distance::DistanceParams dparams = to_distance_params(s->params);
  s->seqs = distance::SequenceSet(s->model->dims());
  s->seqs.reserve(ids.size(), 0);
  EmbeddingScratch scratch;
  for (ClipId id : ids) {
    const std::uint32_t pos = old.seq_of(id);
    if (pos == SearchState::kNoSeq) {  // new (or not embedded before): read it
      auto e = txn.get(t.embeddings, storage::encode_u64(id));
      if (e.status().IsNotFound()) continue;
      if (!e.ok()) return e.status();
      MOCAPDB_RETURN_IF_ERROR(add_embedding(*s, id, *e, dparams, scratch));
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
