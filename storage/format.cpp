#include "storage/format.h"

#include <string>

#include "storage/keys.h"

namespace mocapdb::storage {

Status write_format_version(WriteTxn& txn, Table meta, uint32_t version) {
  return txn.put(meta, kFormatVersionKey, encode_u32(version));
}

Result<uint32_t> read_format_version(const ReadTxn& txn, Table meta) {
  Result<std::string_view> raw = txn.get(meta, kFormatVersionKey);
  if (!raw.ok()) {
    if (raw.status().IsNotFound()) {
      return Status::NotFound("database has no format version (not a mocapdb database, or not initialised)");
    }
    return raw.status();
  }
  Result<uint32_t> version = decode_u32(*raw);
  if (!version.ok()) return version.status().WithContext("meta/format_version");
  return version;
}

Status check_format(const ReadTxn& txn, Table meta, uint32_t oldest_readable, uint32_t newest_readable) {
  Result<uint32_t> version = read_format_version(txn, meta);
  if (!version.ok()) return version.status();
  if (*version < oldest_readable || *version > newest_readable) {
    std::string reads = oldest_readable == newest_readable
                            ? std::to_string(newest_readable)
                            : std::to_string(oldest_readable) + " to " + std::to_string(newest_readable);
    return Status::NotSupported("database format " + std::to_string(*version) + ", this build reads " + reads);
  }
  return Status::OK();
}

}  // namespace mocapdb::storage
