// libFuzzer target: every stored-record decoder of engine/db (records.h,
// index_store.h, the embedding model) on arbitrary bytes, through the same
// verify-then-read path the engine uses on values read from LMDB. A decode
// must return a value or a Status, never crash, hang or allocate without
// bound; what decodes must re-encode and decode again.
//
// Input layout: byte 0 selects the decoder (low 4 bits) and the alignment
// of the value in memory (bits 4-6: LMDB hands out 2-byte aligned values);
// the rest is the stored value. Seeds: corpus/records/ (real records).
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>
#include <string_view>
#include <vector>

#include "engine/db/embedding_model.h"
#include "engine/db/index_store.h"
#include "engine/db/records.h"

using namespace mocapdb;
using namespace mocapdb::db;

namespace {

void require(bool ok) {
  if (!ok) __builtin_trap();
}

// Bitwise equality: decoded floats may be NaN, which == would call different.
bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0);
}

void fuzz_frames(std::string_view v, bool embedding) {
  auto r = embedding ? decode_embedding(v, "fuzz") : decode_features(v, "fuzz");
  if (embedding) {
    // The load path's decoder with buffers holding a previous record, as in
    // a load (primed here with a fixed one, so each input reproduces alone):
    // the same verdict and, bit for bit, the same record as decode_embedding.
    FramesRec reused;
    std::vector<std::uint64_t> scratch;
    FramesRec previous;
    previous.frames = 3;
    previous.dims = 4;
    previous.values.assign(12, 1.5f);
    require(decode_embedding_into(encode_embedding(previous), "fuzz", reused, scratch).ok());
    const Status into = decode_embedding_into(v, "fuzz", reused, scratch);
    require(into.ok() == r.ok());
    if (into.ok()) {
      require(reused.frames == r->frames && reused.dims == r->dims && reused.model_version == r->model_version &&
              reused.values.size() == r->values.size() &&
              same_bits(reused.values, r->values) &&
              std::memcmp(&reused.residual_mean, &r->residual_mean, sizeof(float)) == 0 &&
              std::memcmp(&reused.residual_max, &r->residual_max, sizeof(float)) == 0);
    } else {
      require(reused.values.empty());
    }
  }
  if (!r.ok()) return;
  require(r->values.size() == std::size_t{r->frames} * r->dims);
  std::string again = embedding ? encode_embedding(*r) : encode_features(*r);
  auto back = embedding ? decode_embedding(again, "fuzz") : decode_features(again, "fuzz");
  require(back.ok() && same_bits(back->values, r->values));
}

void fuzz_one(unsigned selector, std::string_view v) {
  switch (selector) {
    case 0:
      if (auto s = decode_state(v); s.ok()) require(decode_state(encode_state(*s)).ok());
      break;
    case 1:
      if (auto p = decode_params(v); p.ok()) require(decode_params(encode_params(*p)).ok());
      break;
    case 2:
      if (auto f = decode_format(v); f.ok()) require(decode_format(encode_format(*f)).ok());
      break;
    case 3:
      if (auto c = decode_clip(v, "fuzz"); c.ok()) {
        auto back = decode_clip(encode_clip(*c, c->format == "bvh" ? 0 : 1), "fuzz");
        require(back.ok() && back->name == c->name && back->tags == c->tags);
      }
      break;
    case 4:
      if (auto m = decode_motion(v, "fuzz"); m.ok()) {
        auto back = decode_motion(encode_motion(*m), "fuzz");
        require(back.ok() && back->values.size() == m->values.size() && back->joints.size() == m->joints.size());
        for (std::size_t j = 0; j < m->joints.size(); ++j) require(back->joints[j].name == m->joints[j].name);
      }
      break;
    case 5: fuzz_frames(v, false); break;
    case 6: fuzz_frames(v, true); break;
    case 7: (void)peek_embedding(v, "fuzz"); break;
    case 8: {
      IndexState s;
      if (decode_index_record(v, s).ok()) {
        IndexState back;
        require(decode_index_record(encode_index_record(s), back).ok());
      }
      break;
    }
    case 9: {
      index::ClipRow row;
      std::uint32_t version = 0;
      (void)decode_refrow(v, 0, "fuzz", &version, row);
      index::ClipRow row8;
      (void)decode_refrow(v, 8, "fuzz", &version, row8);
      break;
    }
    case 10: {
      RefSeq r;
      if (decode_refseq(v, "fuzz", r).ok()) require(r.values.size() == std::size_t{r.frames} * r.dims);
      break;
    }
    case 11: {
      auto m = EmbeddingModel::decode(v, "fuzz", 1);
      if (m.ok()) require(EmbeddingModel::decode((*m)->encode(), "fuzz", 1).ok());
      break;
    }
    default:
      break;
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size < 1) return 0;
  const unsigned selector = data[0] & 15u;
  const std::size_t shift = (data[0] >> 4) & 7u;
  std::vector<std::uint64_t> storage_words((size + shift) / 8 + 1);
  char* base = reinterpret_cast<char*>(storage_words.data()) + shift;
  std::memcpy(base, data + 1, size - 1);
  fuzz_one(selector % 12, std::string_view(base, size - 1));
  return 0;
}
