// The search state derived from the cached one after a write
// (refresh_search_state) must equal a full load of the same snapshot, field
// by field, through inserts, removes (also of reference clips), tag changes,
// and the full reloads a retrain or reindex forces.
#include <doctest/doctest.h>

#include <cstring>
#include <random>

#include "db_test_util.h"
#include "engine/db/database_impl.h"
#include "engine/db/format.h"
#include "engine/db/index_store.h"
#include "engine/db/round_workers.h"
#include "storage/keys.h"

namespace mocapdb::dbtest {
namespace {

void check_same_sequences(const db::SearchState& a, const db::SearchState& b) {
  REQUIRE(a.seqs.size() == b.seqs.size());
  for (std::size_t i = 0; i < a.seqs.size(); ++i) {
    INFO("sequence " << i);
    REQUIRE(a.seqs.id(i) == b.seqs.id(i));
    const auto va = a.seqs.view(i), vb = b.seqs.view(i);
    REQUIRE(va.frames == vb.frames);
    REQUIRE(va.dims == vb.dims);
    CHECK(std::memcmp(va.data, vb.data, sizeof(float) * va.frames * va.dims) == 0);
    const auto sa = a.seqs.full_summary(i), sb = b.seqs.full_summary(i);
    CHECK(sa.upper == sb.upper);
    CHECK(sa.lower == sb.lower);
    CHECK(sa.envelope_radius == sb.envelope_radius);
    CHECK(sa.frame_sum == sb.frame_sum);
    CHECK(sa.norm_sum == sb.norm_sum);
  }
  for (ClipId id = 0; id <= a.state.next_clip_id; ++id) CHECK(a.seq_of(id) == b.seq_of(id));
}

void check_same_index(const db::SearchState& a, const db::SearchState& b) {
  REQUIRE(a.index.has_value() == b.index.has_value());
  if (!a.index) return;
  const auto &x = *a.index, &y = *b.index;
  CHECK(x.version == y.version);
  REQUIRE(x.dri.rows.size() == y.dri.rows.size());
  for (std::size_t i = 0; i < x.dri.rows.size(); ++i) {
    CHECK(x.dri.rows[i].clip == y.dri.rows[i].clip);
    CHECK(x.dri.rows[i].ref_dist == y.dri.rows[i].ref_dist);
    CHECK(x.dri.rows[i].ref_list == y.dri.rows[i].ref_list);
    CHECK(x.dri.rows[i].hub_radius == y.dri.rows[i].hub_radius);
  }
  CHECK(x.dri.hub_neighbors == y.dri.hub_neighbors);
  CHECK(x.dri.hub_fill == y.dri.hub_fill);
  CHECK(x.dri.hub_weight == y.dri.hub_weight);
  CHECK(x.columns.hub == y.columns.hub);
  CHECK(x.columns.hub_max == y.columns.hub_max);
  CHECK(x.hub_by_seq == y.hub_by_seq);
  CHECK(x.hub_by_seq.size() == a.seqs.size());
  CHECK(x.dri.far == y.dri.far);
  CHECK(x.dri.near == y.dri.near);
  REQUIRE(x.dri.references.size() == y.dri.references.size());
  for (std::size_t j = 0; j < x.dri.references.size(); ++j) {
    CHECK(x.dri.references[j].clip == y.dri.references[j].clip);
    CHECK(x.dri.references[j].active == y.dri.references[j].active);
    CHECK(x.dri.references[j].mu == y.dri.references[j].mu);
  }
  REQUIRE(x.dri.samples.size() == y.dri.samples.size());
  for (std::size_t j = 0; j < x.dri.samples.size(); ++j) CHECK(x.dri.samples[j].clip == y.dri.samples[j].clip);
  CHECK(x.columns.ids == y.columns.ids);
  CHECK(x.columns.dist == y.columns.dist);
  CHECK(x.endpoints.dims == y.endpoints.dims);
  CHECK(x.endpoints.frames == y.endpoints.frames);
  CHECK(x.endpoints.values == y.endpoints.values);
  CHECK(x.endpoints.has_sums() == y.endpoints.has_sums());
  CHECK(x.endpoints.sums == y.endpoints.sums);
  CHECK(x.endpoints.norms == y.endpoints.norms);
  CHECK(x.endpoints.size() == x.dri.rows.size());
  CHECK(x.query_frames_lo == y.query_frames_lo);
  CHECK(x.query_frames_hi == y.query_frames_hi);
  if (!x.dri.rows.empty()) CHECK(x.query_frames_lo <= x.query_frames_hi);
  CHECK(x.refs.size() == y.refs.size());
}

void check_same(const db::SearchState& a, const db::SearchState& b) {
  CHECK(a.state.generation == b.state.generation);
  REQUIRE(a.clips.size() == b.clips.size());
  for (const auto& entry : b.clips) {
    const ClipId id = entry.first;
    const ClipInfo& info = entry.second;
    INFO("clip " << id);
    auto it = a.clips.find(id);
    REQUIRE(it != a.clips.end());
    CHECK(it->second.name == info.name);
    CHECK(it->second.tags == info.tags);
    CHECK(it->second.model_version == info.model_version);
    CHECK(it->second.embedded_frames == info.embedded_frames);
    CHECK(it->second.residual_mean == info.residual_mean);
    CHECK(it->second.trim_begin == info.trim_begin);
  }
  check_same_sequences(a, b);
  check_same_index(a, b);
}

// The state record `txn` sees and its model (null before the first build).
std::pair<db::StateRec, std::shared_ptr<const db::EmbeddingModel>> state_and_model(db::DatabaseImpl& impl,
                                                                                  const storage::ReadTxn& txn) {
  auto bytes = txn.get(impl.tables().meta, db::kMetaState);
  REQUIRE(bytes.ok());
  auto state = db::decode_state(*bytes);
  REQUIRE(state.ok());
  std::shared_ptr<const db::EmbeddingModel> model;
  if (state->model_version) {
    auto m = impl.model(txn, state->model_version);
    REQUIRE(m.ok());
    model = *m;
  }
  return {*state, model};
}

// The cached (possibly derived) state of the current snapshot, and a full load of it.
std::pair<std::shared_ptr<const db::SearchState>, std::shared_ptr<const db::SearchState>> both_states(
    db::DatabaseImpl& impl, const storage::ReadTxn* at = nullptr) {
  auto own = impl.env().begin_read();
  REQUIRE(own.ok());
  const storage::ReadTxn* txn = at ? at : &*own;
  auto cached = impl.search_state(*txn);
  REQUIRE_MESSAGE(cached.ok(), cached.status().ToString());
  const auto [state, model] = state_and_model(impl, *txn);
  auto full = db::load_search_state(*txn, impl.tables(), state, model);
  REQUIRE_MESSAGE(full.ok(), full.status().ToString());
  // The sets a load derives from the rows are the stored ones.
  if ((*full)->index) {
    db::IndexState stored;
    REQUIRE(db::load_index_full(*txn, impl.tables(), stored).ok());
    CHECK(stored.dri.far == (*full)->index->dri.far);
    CHECK(stored.dri.near == (*full)->index->dri.near);
    std::size_t far = 0, near = 0;
    for (const auto& set : stored.dri.far) far += set.size();
    for (const auto& set : stored.dri.near) near += set.size();
    CHECK(far > 0);
    CHECK(near > 0);
  }
  return {*cached, *full};
}

TEST_CASE("query_frames_range: half the 1st percentile to the 99th, by nearest rank") {
  using db::query_frames_range;
  CHECK(query_frames_range({}) == std::pair<std::uint32_t, std::uint32_t>{0, 0xFFFFFFFFu});
  CHECK(query_frames_range({10}) == std::pair<std::uint32_t, std::uint32_t>{5, 10});
  CHECK(query_frames_range({96, 63}) == std::pair<std::uint32_t, std::uint32_t>{31, 96});  // the longest is in
  std::vector<std::uint32_t> hundred, two_hundred;
  for (std::uint32_t i = 100; i >= 1; --i) hundred.push_back(i);
  for (std::uint32_t i = 1; i <= 200; ++i) two_hundred.push_back(i + 20);
  CHECK(query_frames_range(hundred) == std::pair<std::uint32_t, std::uint32_t>{0, 99});
  CHECK(query_frames_range(two_hundred) == std::pair<std::uint32_t, std::uint32_t>{11, 218});
}

TEST_CASE("a state derived after each write equals a full load of the snapshot") {
  testing::TempDir dir;
  const auto clips = generate_clips(dir.path() / "clips", 40, 20261213);
  auto db = open_db(dir.path() / "s.mocapdb");
  auto& impl = static_cast<db::DatabaseImpl&>(*db);
  REQUIRE(db->import(std::span(clips).first(20), {}, {}).ok());
  REQUIRE(db->build(small_build()).ok());
  both_states(impl);  // warm the cache

  std::mt19937_64 rng(7);
  std::size_t next_file = 20, derived = 0;
  for (int step = 0; step < 14; ++step) {
    CAPTURE(step);
    auto listed = db->clips();
    REQUIRE(listed.ok());
    const ClipId some = (*listed)[rng() % listed->size()].id;
    const int op = step == 9 ? 3 : step == 12 ? 4 : step == 6 ? 5 : static_cast<int>(rng() % 3);
    if (op == 0 && next_file < clips.size()) {
      REQUIRE(db->import(std::span(clips).subspan(next_file, 2), {}, {}).ok());
      next_file += 2;
    } else if (op == 1) {
      // A removal on a step divisible by 3 takes a reference clip: its reference turns inactive.
      ClipId victim = some;
      auto st = impl.env().begin_read();
      REQUIRE(st.ok());
      auto cur = impl.search_state(*st);
      REQUIRE(cur.ok());
      if (step % 3 == 0 && (*cur)->index) {
        for (const auto& r : (*cur)->index->dri.references)
          if (r.active) victim = r.clip;
      }
      st->end();
      REQUIRE(db->remove(victim).ok());
    } else if (op == 2) {
      REQUIRE(db->write([&](WriteBatch& b) { return b.set_tag(some, "take", std::to_string(step)); }).ok());
    } else if (op == 3) {
      BuildOptions b = small_build();
      b.reindex = true;
      REQUIRE(db->build(b).ok());
    } else if (op == 4) {
      BuildOptions b = small_build();
      b.retrain = true;
      REQUIRE(db->build(b).ok());
    } else {  // a plain build: same model and index, every embedding rewritten
      REQUIRE(db->build(small_build()).ok());
    }
    auto [cached, full] = both_states(impl);
    CHECK_FALSE(full->derived);
    derived += cached->derived;
    if (op >= 3) CHECK_FALSE(cached->derived);  // a new index or model, or rewritten embeddings: loaded in full
    check_same(*cached, *full);
  }
  CHECK(derived >= 7);

  // A reader on an older snapshot than the cache: derived backwards from it.
  REQUIRE(next_file < clips.size());
  auto old_txn = impl.env().begin_read();
  REQUIRE(old_txn.ok());
  REQUIRE(db->import(std::span(clips).subspan(next_file, 1), {}, {}).ok());
  auto listed = db->clips();
  REQUIRE(listed.ok());
  REQUIRE(db->remove(listed->front().id).ok());
  both_states(impl);  // caches the newest state
  auto [older, older_full] = both_states(impl, &*old_txn);
  CHECK(older->derived);
  check_same(*older, *older_full);
  auto report = db->verify();
  REQUIRE(report.ok());
  CHECK(report->problems.empty());
}


TEST_CASE("after 64 derivations the next write's state is loaded in full (compaction), then derivation resumes") {
  testing::TempDir dir;
  const auto clips = generate_clips(dir.path() / "clips", 8, 20261214);
  auto db = open_db(dir.path() / "c.mocapdb");
  auto& impl = static_cast<db::DatabaseImpl&>(*db);
  REQUIRE(db->import(clips, {}, {}).ok());
  REQUIRE(db->build(small_build()).ok());
  both_states(impl);  // the cache: a full load
  auto listed = db->clips();
  REQUIRE(listed.ok());
  const ClipId some = listed->front().id;
  for (std::uint32_t step = 1; step <= 66; ++step) {
    CAPTURE(step);
    REQUIRE(db->write([&](WriteBatch& b) { return b.set_tag(some, "take", std::to_string(step)); }).ok());
    auto [cached, full] = both_states(impl);
    const std::uint32_t expect = step <= 64 ? step : step - 65;  // step 65 reloads in full
    CHECK(cached->derivations == expect);
    CHECK(cached->derived == (expect > 0));
    if (step % 16 == 0 || step >= 64) check_same(*cached, *full);
  }
}

// A full load of the current snapshot on `threads` workers (none: 0), every
// table split into chunks of as few as `min_chunk` entries.
Result<std::shared_ptr<const db::SearchState>> load_on(db::DatabaseImpl& impl, int threads, std::size_t min_chunk) {
  auto txn = impl.env().begin_read();
  REQUIRE(txn.ok());
  const auto [state, model] = state_and_model(impl, *txn);
  std::optional<db::RoundWorkers> workers;
  if (threads > 0) workers.emplace(threads);
  return db::load_search_state(*txn, impl.tables(), state, model, workers ? &*workers : nullptr, min_chunk);
}

TEST_CASE("a load on several workers equals a load on one thread, and reports the same first damaged record") {
  testing::TempDir dir;
  const auto clips = generate_clips(dir.path() / "clips", 23, 20261224);
  auto db = open_db(dir.path() / "w.mocapdb");
  auto& impl = static_cast<db::DatabaseImpl&>(*db);
  REQUIRE(db->import(clips, {}, {}).ok());

  // Clip records only (no model yet), then with the embeddings and the index.
  for (int built = 0; built < 2; ++built) {
    CAPTURE(built);
    if (built) REQUIRE(db->build(small_build()).ok());
    auto one = load_on(impl, 0, db::kLoadMinEntriesPerChunk);
    REQUIRE_MESSAGE(one.ok(), one.status().ToString());
    CHECK((*one)->seqs.size() == (built ? 23u : 0u));
    for (int threads : {1, 2, 3}) {
      for (std::size_t min_chunk : {std::size_t{1}, std::size_t{4}, std::size_t{12}, db::kLoadMinEntriesPerChunk}) {
        CAPTURE(threads);
        CAPTURE(min_chunk);
        auto many = load_on(impl, threads, min_chunk);
        REQUIRE_MESSAGE(many.ok(), many.status().ToString());
        check_same(**many, **one);
      }
    }
  }

  // A derived state whose clip records were read on workers equals a full load.
  auto listed = db->clips();
  REQUIRE(listed.ok());
  {
    auto old = load_on(impl, 0, db::kLoadMinEntriesPerChunk);
    REQUIRE(old.ok());
    REQUIRE(db->write([&](WriteBatch& b) { return b.set_tag((*listed)[5].id, "take", "x"); }).ok());
    auto txn = impl.env().begin_read();
    REQUIRE(txn.ok());
    const db::StateRec state = state_and_model(impl, *txn).first;
    db::RoundWorkers workers(3);
    auto derived = db::refresh_search_state(*txn, impl.tables(), **old, state, &workers, 1);
    REQUIRE_MESSAGE(derived.ok(), derived.status().ToString());
    CHECK((*derived)->derived);
    txn->end();
    auto full = load_on(impl, 0, db::kLoadMinEntriesPerChunk);
    REQUIRE(full.ok());
    check_same(**derived, **full);
    CHECK((*derived)->clips.at((*listed)[5].id).tags.at("take") == "x");
  }

  // Damage, step by step, in several chunks: each time a load on workers
  // reports the error a one-thread load does, and it names what a pass in
  // key order meets first (clip records, then a bad key of the clip table,
  // then embedding records, then a bad key of the embedding table).
  const db::Tables& t = impl.tables();
  const auto id_key = [&](std::size_t i) { return storage::encode_u64((*listed)[i].id); };
  const auto named = [&](const char* table, std::size_t i) {
    return std::string(table) + "/" + std::to_string((*listed)[i].id) + ":";
  };
  const std::string bad_key = "\x01";  // one byte: sorts after every 8-byte id key, fails to decode
  const auto damage = [&](const storage::Table& table, bool sealed, const std::string& key, const char* bytes,
                          const std::string& expect) {
    CAPTURE(expect);
    // Unsealed bytes fail their seal; sealed ones are a record that does not decode.
    const storage::Table handle = sealed ? table : table.with_seal(storage::SealMode::kNone);
    REQUIRE(impl.env().write([&](storage::WriteTxn& w) { return w.put(handle, key, bytes); }).ok());
    auto one = load_on(impl, 0, db::kLoadMinEntriesPerChunk);
    REQUIRE_FALSE(one.ok());
    CHECK(one.status().IsCorruption());
    CHECK_MESSAGE(one.status().ToString().find(expect) != std::string::npos, one.status().ToString());
    for (int threads : {2, 3}) {
      for (std::size_t min_chunk : {std::size_t{1}, std::size_t{5}}) {
        CAPTURE(threads);
        CAPTURE(min_chunk);
        auto many = load_on(impl, threads, min_chunk);
        REQUIRE_FALSE(many.ok());
        CHECK(many.status().ToString() == one.status().ToString());
      }
    }
  };
  damage(t.embeddings, false, id_key(19), "not a record", named("embeddings", 19));
  // In another chunk than 19's on 2 or 3 workers, and first in key order.
  damage(t.embeddings, true, id_key(2), "sealed junk", named("embeddings", 2));
  // A bad key after them does not come first.
  damage(t.embeddings, false, bad_key, "x", named("embeddings", 2));
  // The clip table's bad key comes before every embedding.
  damage(t.clips, false, bad_key, "x", "clips: bad key");
  // A damaged clip record comes before the clip table's bad key.
  damage(t.clips, false, id_key(21), "junk", named("clips", 21));
  damage(t.clips, true, id_key(3), "sealed junk", named("clips", 3));
}

}  // namespace
}  // namespace mocapdb::dbtest
