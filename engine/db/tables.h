// The table handles of an open database.
#pragma once

#include "mocapdb/status.h"
#include "storage/env.h"

namespace mocapdb::db {

struct Tables {
  storage::Table meta, clips, checksums, motion, features, embeddings, models, index, refdist, far, near, refseq,
      tags;
  // Opens (creating when writable) every table with its flags. The tables of
  // one value per key (all but far, near, tags) are sealed as the file's
  // format says (engine/db/format.h): kRequire from kFormatSealed on, else
  // kAccept (as builds before seals wrote them; also for a file without a
  // format record yet).
  static Result<Tables> open(storage::Environment& env);
  // The handles alone, every one without seals, the format record unread
  // (salvage: a file whose format record may be the damage).
  static Result<Tables> open_handles(storage::Environment& env);
  // This mode on every record table (kRequire: what a new file is created with).
  void set_seals(storage::SealMode mode);
  // (name, handle) for iteration by dump/stats/verify.
  std::vector<std::pair<std::string_view, storage::Table>> all() const;
};

}  // namespace mocapdb::db
