// Shared helpers for the test suites.
#pragma once

#include <filesystem>
#include <string>

namespace mocapdb::testing {

// The real-data folder: $MOCAPDB_DATA if set, else <source>/../shared/data.
// Tests that need it call require_data_dir(), which fails the test loudly
// (never skips silently) when the folder is absent.
std::filesystem::path data_dir();
std::filesystem::path require_data_dir();

// Small fixtures committed to the repository (tests/fixtures/...).
std::filesystem::path fixture(const std::string& relative);

// A fresh, empty temporary directory removed when the object dies.
class TempDir {
 public:
  TempDir();
  ~TempDir();
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(const std::string& name) const { return path_ / name; }

 private:
  std::filesystem::path path_;
};

}  // namespace mocapdb::testing
