// The database format version, kept in the "meta" table under the key
// "format_version" as a 4-byte big-endian integer. Opening a file written
// in another format is a clear NotSupported error, never undefined behaviour.
//
// Thread-safety: plain functions over a caller's transaction.
#pragma once

#include <cstdint>
#include <string_view>

#include "mocapdb/status.h"
#include "storage/table.h"
#include "storage/txn.h"

namespace mocapdb::storage {

inline constexpr uint32_t kFormatVersion = 1;
inline constexpr std::string_view kMetaTableName = "meta";
inline constexpr std::string_view kFormatVersionKey = "format_version";

// Records `version` in `meta` (overwrites).
Status write_format_version(WriteTxn& txn, Table meta, uint32_t version = kFormatVersion);

// The recorded version. NotFound if none was written (not a mocapdb
// database, or never initialised); Corruption if the value is malformed.
Result<uint32_t> read_format_version(const ReadTxn& txn, Table meta);

// OK if the recorded version lies in [oldest_readable, newest_readable];
// NotSupported("database format 3, this build reads 1") otherwise.
Status check_format(const ReadTxn& txn, Table meta, uint32_t oldest_readable = kFormatVersion,
                    uint32_t newest_readable = kFormatVersion);

}  // namespace mocapdb::storage
