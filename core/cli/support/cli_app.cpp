#include "dnmap/cli/cli_app.hpp"

#include <exception>
#include <iostream>

#include "dnmap/types.hpp"

namespace dnmap::cli {

const char* version() {
  return DNMAP_VERSION;
}

void setup_app(CLI::App& app, const std::string& program) {
  app.name(program);
  app.set_version_flag("--version", std::string(program) + " " + version(), "print the version and exit");
  app.get_formatter()->column_width(34);
  // Subcommands inherit these when created after this call.
  app.option_defaults()->always_capture_default();
}

void on_selected(CLI::App& sub, Action& action, Action run) {
  sub.callback([&action, run = std::move(run)] { action = run; });
}

namespace {

// "dnmap map", "dnmap-client robot", ...: the deepest subcommand given.
std::string command_path(const CLI::App& app) {
  std::string path = app.get_name();
  const CLI::App* at = &app;
  for (;;) {
    const auto subs = at->get_subcommands();
    if (subs.empty()) break;
    at = subs.front();
    path += " " + at->get_name();
  }
  return path;
}

// For "a subcommand is required": the word given instead, and the ones allowed.
std::string unknown_command(const CLI::App& app, int argc, const char* const* argv) {
  const CLI::App* at = &app;
  std::vector<std::string> path;
  for (auto subs = at->get_subcommands(); !subs.empty(); subs = at->get_subcommands()) {
    at = subs.front();
    path.push_back(at->get_name());
  }
  size_t matched = 0;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (matched < path.size() && a == path[matched]) {
      ++matched;
      continue;
    }
    if (matched == path.size() && !a.empty() && a[0] != '-') {
      std::string names;
      for (const CLI::App* sub : at->get_subcommands([](const CLI::App*) { return true; }))
        names += (names.empty() ? "" : ", ") + sub->get_name();
      return "unknown command '" + a + "' (one of: " + names + ")";
    }
  }
  return "";
}

}  // namespace

int run_app(CLI::App& app, int argc, const char* const* argv, const std::function<int()>& body) {
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::RequiredError& e) {
    const std::string unknown = unknown_command(app, argc, argv);
    std::cerr << command_path(app) << ": error: " << (unknown.empty() ? std::string(e.what()) : unknown)
              << "\n"
              << "Run with --help for more information.\n";
    return kExitUsage;
  } catch (const CLI::ParseError& e) {
    std::cerr << command_path(app) << ": error: " << e.what() << "\n"
              << "Run with --help for more information.\n";
    return kExitUsage;
  } catch (const Error& e) {  // thrown by an option's own check
    std::cerr << command_path(app) << ": error: " << e.what() << "\n";
    return kExitUsage;
  }
  try {
    return body();
  } catch (const Error& e) {
    std::cerr << command_path(app) << ": error: " << e.what() << "\n";
    return kExitUsage;
  } catch (const std::exception& e) {
    std::cerr << command_path(app) << ": internal error: " << e.what() << "\n";
    return kExitFailed;
  }
}

CLI::Option* add_key_option(CLI::App& app, const std::string& name, KeyValues& out, const std::string& key,
                            const std::string& help) {
  const std::string flag =
      name.substr(name.rfind('-') == std::string::npos ? 0 : name.find_first_not_of('-'));
  auto* opt = app.add_option(
      name,
      [&out, key, flag](const CLI::results_t& values) {
        for (const auto& v : values) {
          if (!key.empty()) {
            out.emplace_back(key, v);
            continue;
          }
          const auto eq = v.find('=');
          if (eq == std::string::npos || eq == 0)
            throw CLI::ValidationError("--" + flag, "takes section.key=value, got '" + v + "'");
          out.emplace_back(v.substr(0, eq), v.substr(eq + 1));
        }
        return true;
      },
      help);
  // Each occurrence takes one value and is recorded when it is read, so the order typed is kept.
  opt->expected(1)->multi_option_policy(CLI::MultiOptionPolicy::TakeAll)->trigger_on_parse();
  return opt;
}

void add_config_options(CLI::App& app, ConfigOptions& options, const std::string& file_help,
                        const std::string& lister) {
  app.add_option("-c,--config", options.file, file_help)->check(CLI::ExistingFile)->group("Configuration");
  add_key_option(app, "--set", options.sets, "",
                 "override one key, SECTION.KEY=VALUE (repeatable; `" + lister + "` lists them)")
      ->type_name("SECTION.KEY=V")
      ->group("Configuration");
}

void add_print_config(CLI::App& app, PrintConfig& options) {
  app.add_flag("--print-config", options.print,
               "print every configuration key with its effective value and exit")
      ->group("Configuration");
  app.add_option("--format", options.format, "format of --print-config")
      ->check(CLI::IsMember({"yaml", "markdown"}))
      ->group("Configuration");
}

}  // namespace dnmap::cli
