// Helpers shared by the storage test files.
#pragma once

#include <doctest/doctest.h>

#include <memory>
#include <string>

#include "storage/env.h"
#include "test_support.h"

namespace mocapdb::storage::testutil {

inline EnvOptions fast_options() {
  EnvOptions o;
  o.no_sync = true;
  return o;
}

inline std::unique_ptr<Environment> open_env(const std::filesystem::path& file,
                                             const EnvOptions& o = fast_options()) {
  auto env = Environment::open(file, o);
  REQUIRE_MESSAGE(env.ok(), env.status().ToString());
  return std::move(env).value();
}

inline Table open_table(Environment& env, std::string_view name, TableFlags f = TableFlags::kNone) {
  auto t = env.table(name, f);
  REQUIRE_MESSAGE(t.ok(), t.status().ToString());
  return *t;
}

inline std::string get_or(const Environment& env, Table t, std::string_view key,
                          std::string fallback = "<missing>") {
  auto txn = env.begin_read();
  REQUIRE_MESSAGE(txn.ok(), txn.status().ToString());
  auto v = txn->get(t, key);
  return v.ok() ? std::string(*v) : fallback;
}

}  // namespace mocapdb::storage::testutil
