// Randomised operations against an in-memory model (STYLE.md rule 8):
// puts, overwrites, deletes, duplicate sets, aborted and map-growing
// transactions, checked after every transaction and after reopening.
#include <doctest/doctest.h>

#include <map>
#include <random>
#include <set>

#include "storage/keys.h"
#include "storage_test_util.h"

using namespace mocapdb::storage;
using namespace mocapdb::storage::testutil;
using mocapdb::Status;
using mocapdb::testing::TempDir;

namespace {

struct Model {
  std::map<std::string, std::string> rows;
  std::map<std::string, std::set<std::string>> sets;
};

// Applies one random operation to both the transaction and the model.
Status random_op(std::mt19937& rng, WriteTxn& w, Table rows, Table sets, Model& m) {
  std::string key = encode_u64(rng() % 300);
  switch (rng() % 6) {
    case 0:
    case 1: {
      std::string value(1 + rng() % (rng() % 10 == 0 ? 20000 : 300), static_cast<char>('a' + rng() % 26));
      m.rows[key] = value;
      return w.put(rows, key, value);
    }
    case 2: {
      Status s = w.del(rows, key);
      bool had = m.rows.erase(key) == 1;
      return (s.IsNotFound() && !had) ? Status::OK() : s;
    }
    case 3:
    case 4: {
      std::string member = encode_u64(rng() % 50);
      m.sets[key].insert(member);
      return w.put(sets, key, member);
    }
    default: {
      std::string member = encode_u64(rng() % 50);
      Status s = w.del_dup(sets, key, member);
      auto it = m.sets.find(key);
      bool had = it != m.sets.end() && it->second.erase(member) == 1;
      if (it != m.sets.end() && it->second.empty()) m.sets.erase(it);
      return (s.IsNotFound() && !had) ? Status::OK() : s;
    }
  }
}

void check_against(const Environment& env, Table rows, Table sets, const Model& m, unsigned seed, int step) {
  auto txn = env.begin_read();
  REQUIRE(txn.ok());
  Cursor c = txn->cursor(rows);
  auto it = m.rows.begin();
  for (bool ok = c.first(); ok; ok = c.next(), ++it) {
    REQUIRE_MESSAGE(it != m.rows.end(), "seed " << seed << " step " << step << ": extra row");
    REQUIRE_MESSAGE((c.key() == it->first && c.value() == it->second), "seed " << seed << " step " << step);
  }
  REQUIRE_MESSAGE(it == m.rows.end(), "seed " << seed << " step " << step << ": missing rows");
  Cursor d = txn->cursor(sets);
  uint64_t members = 0;
  for (const auto& [key, set] : m.sets) {
    REQUIRE_MESSAGE(d.seek_exact(key), "seed " << seed << " step " << step);
    REQUIRE(*d.count_dups() == set.size());
    auto member = set.begin();
    for (bool ok = d.first_dup(); ok; ok = d.next_dup(), ++member) REQUIRE(d.value() == *member);
    members += set.size();
  }
  REQUIRE(*txn->entries(sets) == members);
}

}  // namespace

TEST_CASE("random transactions agree with a model, including aborts and map growth") {
  const unsigned seed = std::random_device{}();
  MESSAGE("model test seed " << seed);
  std::mt19937 rng(seed);
  TempDir dir;
  EnvOptions o = fast_options();
  o.initial_map_size = 64 << 10;  // grows many times
  Model committed;
  {
    auto env = open_env(dir / "db", o);
    Table rows = open_table(*env, "rows");
    Table sets = open_table(*env, "sets", TableFlags::kDupFixed);
    for (int step = 0; step < 150; ++step) {
      bool abort = rng() % 5 == 0;
      int ops = 1 + static_cast<int>(rng() % 40);
      unsigned txn_seed = static_cast<unsigned>(rng());
      Model attempt;
      Status s = env->write([&](WriteTxn& w) {
        attempt = committed;  // fn may run again after map growth: start over
        std::mt19937 txn_rng(txn_seed);
        for (int i = 0; i < ops; ++i) MOCAPDB_RETURN_IF_ERROR(random_op(txn_rng, w, rows, sets, attempt));
        return abort ? Status::Aborted("random abort") : Status::OK();
      });
      if (abort) {
        REQUIRE_MESSAGE(s.code() == Status::Code::kAborted, s.ToString());
      } else {
        REQUIRE_MESSAGE(s.ok(), "seed " << seed << " step " << step << ": " << s.ToString());
        committed = attempt;
      }
      check_against(*env, rows, sets, committed, seed, step);
    }
    CHECK(env->map_size() > (64u << 10));
  }
  auto env = open_env(dir / "db", o);
  check_against(*env, open_table(*env, "rows"), open_table(*env, "sets", TableFlags::kDupFixed), committed, seed, -1);
}
