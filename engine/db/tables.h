// The table handles of an open database.
#pragma once

#include "mocapdb/status.h"
#include "storage/env.h"

namespace mocapdb::db {

struct Tables {
  storage::Table meta, clips, checksums, motion, features, embeddings, models, index, refdist, far, near, refseq,
      tags;
  // Opens (creating when writable) every table with its flags.
  static Result<Tables> open(storage::Environment& env);
  // (name, handle) for iteration by dump/stats/verify.
  std::vector<std::pair<std::string_view, storage::Table>> all() const;
};

}  // namespace mocapdb::db
