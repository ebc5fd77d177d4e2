// `nanoloop serve` as a client verb: --listen, --token-file, --www, and the global options.
#include <memory>

#include "nanoloop/daemon/client/detail.hpp"
#include "nanoloop/daemon/gateway/gateway.hpp"

namespace nanoloop::daemon::gateway {

void add_serve_command(CLI::App& app) {
  struct Args {
    client::detail::Common c;
    ServeOptions o;
  };
  auto a = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand(
      "serve",
      "serve the dashboard, the HTTP API and the WebSocket streams of every daemon on "
      "the domain (README \"Dashboard and HTTP API\")");
  sub->add_option("--listen", a->o.listen,
                  "HOST:PORT to listen on; anything but loopback needs --token-file")
      ->capture_default_str();
  sub->add_option("--token-file", a->o.token_file,
                  "file holding the token (owner-readable only) every /api and /ws request must "
                  "carry: Authorization: Bearer TOKEN, or ?token=TOKEN");
  sub->add_option("--www", a->o.www_dir, "the page's directory (default: the installed page)");
  sub->add_option("--keep-off-cpu", a->o.keep_off_cpu,
                  "keep every thread of the gateway off this CPU: the loop.realtime.cpu of a "
                  "daemon on this host whose CPU is not isolated (README \"Dashboard and HTTP "
                  "API\")");
  client::detail::add_common(sub, a->c);
  sub->callback([a] {
    client::detail::run("serve", [&] {
      ServeOptions o = a->o;
      o.endpoint = client::detail::endpoint(a->c);
      serve(o);
    });
  });
}

}  // namespace nanoloop::daemon::gateway
