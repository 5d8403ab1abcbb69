// Table: a handle to one named LMDB database inside an Environment.
//
// A Table is a small value (copyable) obtained from Environment::table();
// it stays valid for the lifetime of the Environment that produced it and
// may be used by any transaction of that Environment begun after it was
// obtained.
#pragma once

#include <cstdint>
#include <string_view>

#include "storage/seal.h"

namespace mocapdb::storage {

// Persistent per-table flags (fixed when the table is created).
enum class TableFlags : uint32_t {
  kNone = 0,
  kDupSort = 1,   // several sorted values per key (sets: far/near, tags)
  kDupFixed = 2,  // all values of a key have one size; implies kDupSort
};

constexpr TableFlags operator|(TableFlags a, TableFlags b) {
  return static_cast<TableFlags>(static_cast<uint32_t>(a) | static_cast<uint32_t>(b));
}
constexpr bool has_flag(TableFlags set, TableFlags f) {
  return (static_cast<uint32_t>(set) & static_cast<uint32_t>(f)) != 0;
}

class Table {
 public:
  Table() = default;  // an invalid handle; every operation on it fails

  bool valid() const { return valid_; }
  // Views a name owned by the Environment (valid while it lives).
  std::string_view name() const { return name_; }
  TableFlags flags() const { return flags_; }
  unsigned int dbi() const { return dbi_; }  // LMDB handle (storage-internal use)
  // How puts, gets and cursors of this handle seal values (storage/seal.h;
  // puts seal only in kRequire).
  // Not stored in the file: the owner of the file decides from its format.
  // Sealing is for tables of one value per key (not kDupSort).
  SealMode seal() const { return seal_; }
  // This handle with another seal mode (same table). A kDupSort table keeps
  // kNone: its values are sorted set members, compared by LMDB as they are.
  Table with_seal(SealMode mode) const {
    Table t = *this;
    if (!has_flag(flags_, TableFlags::kDupSort) && !has_flag(flags_, TableFlags::kDupFixed)) t.seal_ = mode;
    return t;
  }
  // Whether read transactions check the table's pages before reading it
  // (ReadTxn::check_pages; default true). unchecked(): for salvage, which
  // reads a damaged table key by key and takes LMDB's per-lookup errors.
  bool checked() const { return checked_; }
  Table unchecked() const {
    Table t = *this;
    t.checked_ = false;
    return t;
  }

 private:
  friend class Environment;
  friend class ReadTxn;
  Table(const void* owner, unsigned int dbi, std::string_view name, TableFlags flags)
      : owner_(owner), dbi_(dbi), name_(name), flags_(flags), valid_(true) {}

  const void* owner_ = nullptr;  // the Environment; guards against mixing files

  unsigned int dbi_ = 0;
  std::string_view name_;
  TableFlags flags_ = TableFlags::kNone;
  SealMode seal_ = SealMode::kNone;
  bool checked_ = true;
  bool valid_ = false;
};

}  // namespace mocapdb::storage
