// `nanoloop security init DIR` and `nanoloop security add NAME`: the lab CA for DDS Security
// (README "Securing the lab network"; the work is daemon/security/lab_ca.hpp).
#include <fmt/format.h>

#include <iostream>
#include <memory>

#include "nanoloop/daemon/client/detail.hpp"
#include "nanoloop/daemon/security/files.hpp"
#include "nanoloop/daemon/security/lab_ca.hpp"

namespace nanoloop::daemon::client::detail {

void add_security_commands(CLI::App& app) {
  CLI::App* sec =
      app.add_subcommand("security", "DDS Security: the lab CA, identities and their permissions");
  sec->require_subcommand(1);

  auto init = std::make_shared<security::InitOptions>();
  CLI::App* i = sec->add_subcommand("init", "make a lab CA and the signed governance in DIR");
  i->add_option("DIR", init->dir,
                "the lab directory (keep it, ca.key above all, off the lab network)")
      ->required();
  i->add_flag(
      "--encrypt,!--no-encrypt", init->encrypt,
      "encrypt the topics' data (default: authenticated and signed-off access, data in clear)");
  i->add_flag(
      "--protect-discovery", init->protect_discovery,
      "also encrypt discovery and liveliness (hides topic names and endpoints from the network)");
  i->add_option("--days", init->days, "the CA's validity in days (default 3650)");
  i->callback([init] {
    run("security init", [&] {
      security::init_lab(*init);
      std::cout << fmt::format(
          "nanoloop security init: lab CA {}/ca.pem, governance {}/governance.p7s (data {}, "
          "discovery {})\n"
          "next: nanoloop security add NAME --role daemon|operator|observer --dir {}\n",
          init->dir, init->dir, init->encrypt ? "encrypted" : "in clear, authenticated",
          init->protect_discovery ? "encrypted" : "in clear", init->dir);
    });
  });

  auto add = std::make_shared<security::AddOptions>();
  auto role = std::make_shared<std::string>();
  CLI::App* a = sec->add_subcommand(
      "add", "issue an identity (certificate and signed permissions) of the lab CA");
  a->add_option("NAME", add->name, "the identity's name (its certificate's CN)")->required();
  a->add_option("--dir", add->dir, "the lab directory of `security init` (default $NANOLOOP_LAB)")
      ->envname("NANOLOOP_LAB")
      ->required();
  a->add_option(
       "--role", *role,
       "daemon: publishes Status, Reply, Telemetry and reads requests; operator: sends requests "
       "to its daemons and reads everything; observer: reads Status, Reply, Telemetry only")
      ->required()
      ->check(CLI::IsMember({"daemon", "operator", "observer"}));
  a->add_option("--daemons", add->daemons,
                "operator: the daemons it may drive, a name or a pattern with * and ? (default *)");
  a->add_option("--days", add->days, "validity in days (default 365)");
  a->callback([add, role] {
    run("security add", [&] {
      add->role = *role == "daemon"     ? security::Role::kDaemon
                  : *role == "operator" ? security::Role::kOperator
                                        : security::Role::kObserver;
      const std::string dir = security::add_identity(*add);
      std::cout << fmt::format(
          "nanoloop security add: {} ({}{}), {} days: {}\n", add->name, *role,
          add->role == security::Role::kOperator ? " of daemons " + add->daemons : std::string(),
          add->days, dir);
      std::cout << (add->role == security::Role::kDaemon
                        ? fmt::format(
                              "use it in the daemon's config: dds: {{security: {{dir: {}}}}}\n",
                              dir)
                        : fmt::format(
                              "use it: nanoloop --security {} status   (or NANOLOOP_SECURITY={})\n",
                              dir, dir));
    });
  });
}

}  // namespace nanoloop::daemon::client::detail
