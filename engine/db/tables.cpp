#include "engine/db/tables.h"

#include "engine/db/format.h"
#include "engine/db/records.h"

namespace mocapdb::db {

Result<Tables> Tables::open_handles(storage::Environment& env) {
  using storage::TableFlags;
  Tables t;
  const TableFlags set = TableFlags::kDupSort | TableFlags::kDupFixed;
  struct Spec {
    std::string_view name;
    storage::Table* handle;
    TableFlags flags;
  } specs[] = {
      {table::kMeta, &t.meta, TableFlags::kNone},         {table::kClips, &t.clips, TableFlags::kNone},
      {table::kChecksums, &t.checksums, TableFlags::kNone}, {table::kMotion, &t.motion, TableFlags::kNone},
      {table::kFeatures, &t.features, TableFlags::kNone}, {table::kEmbeddings, &t.embeddings, TableFlags::kNone},
      {table::kModels, &t.models, TableFlags::kNone},     {table::kIndex, &t.index, TableFlags::kNone},
      {table::kRefDist, &t.refdist, TableFlags::kNone},   {table::kFar, &t.far, set},
      {table::kNear, &t.near, set},                       {table::kRefSeq, &t.refseq, TableFlags::kNone},
      {table::kTags, &t.tags, set},
  };
  for (auto& s : specs) {
    auto h = env.table(s.name, s.flags);
    if (!h.ok()) return h.status().WithContext("table " + std::string(s.name));
    *s.handle = *h;
  }
  t.set_seals(storage::SealMode::kNone);
  return t;
}

Result<Tables> Tables::open(storage::Environment& env) {
  auto opened = open_handles(env);
  if (!opened.ok()) return opened.status();
  Tables t = *opened;
  // The format record (itself sealed from format 3 on) says which mode the
  // file's records are in; a file without one yet is its creator's to set.
  t.set_seals(storage::SealMode::kAccept);
  auto txn = env.begin_read();
  if (!txn.ok()) return txn.status();
  auto f = txn->get(t.meta, kMetaFormat);
  if (f.ok()) {
    auto v = decode_format(*f);
    if (v.ok() && *v >= kFormatSealed) t.set_seals(storage::SealMode::kRequire);  // a bad record: the opener reports it
  } else if (!f.status().IsNotFound()) {
    return f.status();
  }
  return t;
}

void Tables::set_seals(storage::SealMode mode) {
  // far, near and tags are LMDB-sorted sets of u64 ids, never sealed
  // (verify checks them against the records they derive from).
  for (storage::Table* r :
       {&meta, &clips, &checksums, &motion, &features, &embeddings, &models, &index, &refdist, &refseq})
    *r = r->with_seal(mode);
}


std::vector<std::pair<std::string_view, storage::Table>> Tables::all() const {
  return {{table::kMeta, meta},       {table::kClips, clips},     {table::kChecksums, checksums},
          {table::kMotion, motion},   {table::kFeatures, features}, {table::kEmbeddings, embeddings},
          {table::kModels, models},   {table::kIndex, index},     {table::kRefDist, refdist},
          {table::kFar, far},         {table::kNear, near},       {table::kRefSeq, refseq},
          {table::kTags, tags}};
}

}  // namespace mocapdb::db
