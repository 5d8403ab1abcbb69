#include "test_support.h"

#include <doctest/doctest.h>

#include <cstdlib>
#include <random>

namespace mocapdb::testing {

std::filesystem::path data_dir() {
  if (const char* env = std::getenv("MOCAPDB_DATA"); env && *env) return env;
  return std::filesystem::path(MOCAPDB_SOURCE_DIR) / ".." / "shared" / "data";
}

std::filesystem::path require_data_dir() {
  auto dir = data_dir();
  if (!std::filesystem::is_directory(dir / "bandai") || !std::filesystem::is_directory(dir / "cmu")) {
    FAIL("real data folder not found at " << dir.string()
         << " (set MOCAPDB_DATA to the folder holding bandai/ and cmu/)");
  }
  return dir;
}

std::filesystem::path fixture(const std::string& relative) {
  return std::filesystem::path(MOCAPDB_SOURCE_DIR) / "tests" / "fixtures" / relative;
}

TempDir::TempDir() {
  std::random_device rd;
  auto base = std::filesystem::temp_directory_path();
  for (int attempt = 0; attempt < 100; ++attempt) {
    auto candidate = base / ("mocapdb-test-" + std::to_string(rd()));
    if (std::filesystem::create_directory(candidate)) {
      path_ = candidate;
      return;
    }
  }
  FAIL("could not create a temporary directory");
}

TempDir::~TempDir() {
  std::error_code ec;
  std::filesystem::remove_all(path_, ec);
}

}  // namespace mocapdb::testing
