// The one place where LMDB's integer return codes become Status values
// (STYLE.md rule 3). Nothing outside storage/ sees a raw LMDB code.
//
// Thread-safety: pure function.
#pragma once

#include <string_view>

#include "mocapdb/status.h"

namespace mocapdb::storage {

// Maps an LMDB or errno return code to a Status whose message is
// "<what>: <mdb_strerror text>". rc == 0 gives OK.
//   MDB_NOTFOUND                      -> NotFound
//   MDB_KEYEXIST                      -> AlreadyExists
//   MDB_CORRUPTED, MDB_PAGE_NOTFOUND,
//   MDB_INVALID                       -> Corruption
//   MDB_VERSION_MISMATCH              -> NotSupported
//   MDB_MAP_FULL, *_FULL, ENOSPC,
//   EFBIG, EDQUOT, ENOMEM             -> ResourceExhausted
//   MDB_INCOMPATIBLE, MDB_BAD_*,
//   EINVAL                            -> InvalidArgument
//   EAGAIN, EBUSY                     -> Busy
//   ENOENT                            -> NotFound
//   anything else (errno, MDB_PANIC)  -> IOError
Status lmdb_status(int rc, std::string_view what);

}  // namespace mocapdb::storage
