// mocapdb — the command-line tool. Thin: every command is a call into the
// public API. Exit codes: 0 success, 1 failure (one line on stderr),
// 2 usage error, 3 problems found (verify; salvage lost clips; stats without the search state).
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <iostream>

#include "cli.h"
#include "mocapdb/version.h"

namespace {

// What a command printed must have reached its file: a full disk under
// `export DB 1 > clip.bvh` or `ls --json > list` is a failure, not exit 0
// with a truncated file.
int finish_output(int code) {
  std::cout.flush();
  errno = 0;
  if (std::fflush(stdout) == 0 && !std::ferror(stdout) && !std::cout.fail()) return code;
  const int err = errno;
  std::fprintf(stderr, "mocapdb: writing the standard output failed%s%s\n", err ? ": " : "",
               err ? std::strerror(err) : "");
  return code == 0 ? 1 : code;
}

}  // namespace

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
    return finish_output(code == 0 ? 0 : 2);
  } catch (const mocapdb::cli::CommandError& e) {
    std::fprintf(stderr, "mocapdb: %s\n", e.message.c_str());
    return finish_output(e.code);
  }
  return finish_output(0);
}
