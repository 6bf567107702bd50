// pmdctl: the tool from a shell (docs/pmdctl.md). Every command talks to
// pmdd through the SDK (pmd::Client); --json prints what scripts read.
// Exit codes (docs/pmdctl.md): 0 ok, 1 the tool refused or failed (the
// fault is printed), 2 usage, 3 cannot connect, 4 not authorized, 5 not
// served by this pmdd, 6 cannot write the output file, 7 a verification
// that did not pass. One file per command group (cmd_*.cpp); this one
// holds the global options and the parse.
#include <cstdlib>

#include <CLI/CLI.hpp>

#include "base/version.hpp"
#include "pmdctl/common.hpp"

namespace {

void add_global_options(CLI::App& app, pmdctl::Globals& g) {
  const char* env = std::getenv("PMDD_SOCKET");
  if (env != nullptr && *env != 0) g.socket = env;
  auto* sock = app.add_option("--socket", g.socket, "pmdd's Unix socket (default $PMDD_SOCKET, else /var/lib/pmdd/pmdd.sock)");
  auto* host = app.add_option("--host", g.host, "pmdd over TCP, HOST:PORT (instead of the socket)")->excludes(sock);
  auto* tls_cert = app.add_option("--tls-cert", g.tls_cert,
                                  "TLS with HOST:PORT, trusting this certificate alone (PEM: the tool's <state-dir>/tls/cert.pem copied from it)");
  auto* tls_fp = app.add_option("--tls-fingerprint", g.tls_fingerprint,
                                "TLS with HOST:PORT, accepting the one certificate of this SHA-256 (SHA256:AB:CD:..., as pmdd logs it)")
                     ->excludes(tls_cert);
  app.add_option("--tls-name", g.tls_name, "the name --tls-cert's certificate must carry (default pmdd, what pmdd's own carries)")
      ->needs(tls_cert);
  tls_cert->needs(host);
  tls_fp->needs(host);
  app.add_option("--token-file", g.token_file, "tokens file, `ROLE TOKEN` per line (default <socket dir>/tokens)");
  app.add_option("--token", g.token, "the token itself (instead of the tokens file)");
  app.add_option("--role", g.role, "viewer, operator, engineer or admin (default: the highest in the tokens file)")
      ->check(CLI::IsMember({"viewer", "operator", "engineer", "admin"}));
  app.add_option("--timeout", g.timeout_s, "deadline of each call, s")->check(CLI::Range(0.1, 3600.0));
  app.add_flag("--json", g.json, "print JSON for scripts (errors too, on stdout, besides the message on stderr)");
}

}  // namespace

int main(int argc, char** argv) {
  using namespace pmdctl;
  CLI::App app{"pmdctl: talk to pmdd, the wafer stress mapper's daemon (docs/pmdctl.md)"};
  app.set_version_flag("--version", pmd::version_line("pmdctl"));
  app.require_subcommand(1);
  app.fallthrough();
  Globals g;
  add_global_options(app, g);
  int code = kOk;
  add_status_commands(app, g, &code);
  add_recipe_commands(app, g, &code);
  add_measure_commands(app, g, &code);
  add_results_commands(app, g, &code);
  add_calibrate_commands(app, g, &code);
  add_plc_command(app, g, &code);
  add_config_commands(app, g, &code);
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    app.exit(e);
    return e.get_exit_code() == 0 ? kOk : kUsage;
  }
  return code;
}
