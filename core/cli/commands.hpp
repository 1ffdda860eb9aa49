#pragma once
// The dnmap tool's subcommands. Each takes the arguments after its name and returns an exit code:
// 0 success, 1 the job ran and failed (e.g. a quality threshold), 2 bad usage or bad input.
#include <string>
#include <vector>

namespace dnmap::cli {

using CommandFn = int (*)(int argc, const char* const* argv);

struct Command {
  const char* name;
  const char* summary;
  CommandFn run;
};

int cmd_bench(int argc, const char* const* argv);  // core/bench/bench_engine.cpp

// The table lives in main.cpp; one line per subcommand.
const std::vector<Command>& commands();

constexpr int kExitOk = 0;
constexpr int kExitFailed = 1;
constexpr int kExitUsage = 2;

}  // namespace dnmap::cli
