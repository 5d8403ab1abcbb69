// mocapdb — the command-line tool. Thin: every command is a call into the
// public API. Exit codes: 0 success, 1 failure (one line on stderr),
// 2 usage error, 3 problems found (verify; salvage lost clips; stats without the search state).
#include <cstdio>

#include "cli.h"
#include "mocapdb/version.h"

int main(int argc, char** argv) {
  CLI::App app{"mocapdb " MOCAPDB_VERSION_STRING " — motion-capture retrieval database"};
  app.set_version_flag("--version", MOCAPDB_VERSION_STRING);
  app.require_subcommand(1);
  mocapdb::cli::add_admin_commands(app);
  mocapdb::cli::add_import_command(app);
  mocapdb::cli::add_build_command(app);
  mocapdb::cli::add_query_commands(app);
  mocapdb::cli::add_bench_commands(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // CLI11 prints the message (or the help); its own codes (105-116) would
    // contradict the documented 2 for a usage error.
    const int code = app.exit(e);
    return code == 0 ? 0 : 2;
  } catch (const mocapdb::cli::CommandError& e) {
    std::fprintf(stderr, "mocapdb: %s\n", e.message.c_str());
    return e.code;
  }
  return 0;
}
