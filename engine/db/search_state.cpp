#include "engine/db/format.h"
#include "engine/db/index_store.h"
#include "storage/keys.h"

namespace mocapdb::db {

Result<std::shared_ptr<const SearchState>> load_search_state(const storage::ReadTxn& txn, const Tables& t,
                                                             const StateRec& state,
                                                             std::shared_ptr<const EmbeddingModel> model) {
  auto s = std::make_shared<SearchState>();
  s->state = state;
  s->model = std::move(model);
  if (auto p = txn.get(t.meta, kMetaParams); p.ok()) {
    auto params = decode_params(*p);
    if (!params.ok()) return params.status();
    s->params = *params;
  } else if (!p.status().IsNotFound()) {
    return p.status();
  }
  {
    auto c = txn.cursor(t.clips);
    for (bool ok = c.first(); ok; ok = c.next()) {
      auto id = storage::decode_u64(c.key());
      if (!id.ok()) return Status::Corruption("clips: bad key");
      auto info = decode_clip(c.value(), "clips/" + std::to_string(*id));
      if (!info.ok()) return info.status();
      s->clips.emplace(*id, std::move(info).value());
    }
    MOCAPDB_RETURN_IF_ERROR(c.status());
  }
  if (!s->model) return std::shared_ptr<const SearchState>(std::move(s));
  const distance::DistanceParams dparams = to_distance_params(s->params);
  s->seqs = distance::SequenceSet(s->model->dims());
  auto c = txn.cursor(t.embeddings);
  for (bool ok = c.first(); ok; ok = c.next()) {
    auto id = storage::decode_u64(c.key());
    if (!id.ok()) return Status::Corruption("embeddings: bad key");
    std::string context = "embeddings/" + std::to_string(*id);
    auto e = decode_embedding(c.value(), context);
    if (!e.ok()) return e.status();
    if (e->model_version != state.model_version) continue;  // verify reports stale embeddings
    if (e->dims != s->model->dims()) return Status::Corruption(context + ": dims disagree with the model");
    auto it = s->clips.find(*id);
    if (it != s->clips.end()) {
      it->second.model_version = e->model_version;
      it->second.embedded_frames = e->frames;
      it->second.residual_mean = e->residual_mean;
    }
    distance::SeqView view{e->values.data(), e->frames, e->dims};
    if (*id >= state.next_clip_id || *id >= SearchState::kNoSeq)
      return Status::Corruption(context + ": clip id beyond the next id " + std::to_string(state.next_clip_id));
    if (s->seq_by_id.size() <= *id) s->seq_by_id.resize(*id + 1, SearchState::kNoSeq);
    s->seq_by_id[*id] = static_cast<std::uint32_t>(s->seqs.size());
    MOCAPDB_RETURN_IF_ERROR(s->seqs.checked_add(*id, view, distance::summarize(view, dparams)).WithContext(context));
  }
  MOCAPDB_RETURN_IF_ERROR(c.status());
  if (state.index_version != 0) {
    IndexState idx;
    MOCAPDB_RETURN_IF_ERROR(load_index_full(txn, t, idx));
    if (idx.model_version == state.model_version) {
      idx.columns = index::make_ref_columns(idx.dri);
      s->index = std::move(idx);
    }
  }
  return std::shared_ptr<const SearchState>(std::move(s));
}

}  // namespace mocapdb::db
