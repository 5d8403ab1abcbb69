// Opens (creates) a database through the installed public API only.
#include <mocapdb/database.h>
#include <mocapdb/version.h>

#include <cstdio>

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: consumer DB\n");
    return 2;
  }
  auto db = mocapdb::Database::open(argv[1], mocapdb::Options{});
  if (!db.ok()) {
    std::fprintf(stderr, "open failed: %s\n", db.status().ToString().c_str());
    return 1;
  }
  auto stats = (*db)->stats();
  if (!stats.ok()) {
    std::fprintf(stderr, "stats failed: %s\n", stats.status().ToString().c_str());
    return 1;
  }
  std::printf("consumer: mocapdb %s, %llu clips\n", MOCAPDB_VERSION_STRING,
              static_cast<unsigned long long>(stats->clips));
  return 0;
}
