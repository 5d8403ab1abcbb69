#include "storage/lmdb_status.h"

#include <lmdb.h>

#include <cerrno>
#include <string>

namespace mocapdb::storage {

namespace {

std::string describe(int rc, std::string_view what) {
  std::string msg(what);
  msg += ": ";
  msg += mdb_strerror(rc);
  return msg;
}

}  // namespace

Status lmdb_status(int rc, std::string_view what) {
  switch (rc) {
    case MDB_SUCCESS:
      return Status::OK();
    case MDB_NOTFOUND:
    case ENOENT:
      return Status::NotFound(describe(rc, what));
    case MDB_KEYEXIST:
      return Status::AlreadyExists(describe(rc, what));
    case MDB_CORRUPTED:
    case MDB_PAGE_NOTFOUND:
    case MDB_INVALID:
      return Status::Corruption(describe(rc, what));
    case MDB_VERSION_MISMATCH:
      return Status::NotSupported(describe(rc, what));
    case MDB_MAP_FULL:
    case MDB_DBS_FULL:
    case MDB_READERS_FULL:
    case MDB_TLS_FULL:
    case MDB_TXN_FULL:
    case MDB_CURSOR_FULL:
    case MDB_PAGE_FULL:
    case ENOSPC:
    case EFBIG:   // file size limit (RLIMIT_FSIZE, file system maximum)
    case EDQUOT:
    case ENOMEM:
      return Status::ResourceExhausted(describe(rc, what));
    case MDB_INCOMPATIBLE:
    case MDB_BAD_RSLOT:
    case MDB_BAD_VALSIZE:
    case MDB_BAD_DBI:
    case EINVAL:
      return Status::InvalidArgument(describe(rc, what));
    case MDB_BAD_TXN:
      return Status::FailedPrecondition(describe(rc, what));
    case EAGAIN:
    case EBUSY:
      return Status::Busy(describe(rc, what));
    default:
      return Status::IOError(describe(rc, what));
  }
}

}  // namespace mocapdb::storage
