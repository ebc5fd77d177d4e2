#pragma once
// `nanoloop autotune AXIS --config FILE --method M --excitation SPEC [targets]` (autotune.hpp);
// without --config on the running daemon through the client's DaemonRunner, and with --apply
// the designed controller sent to it (select-controller) when the measured margins meet the
// floors.

#include <CLI/CLI.hpp>
#include <memory>

#include "nanoloop/daemon/identify_command.hpp"

namespace nanoloop::daemon {

void add_autotune_command(CLI::App& app, std::shared_ptr<const DaemonRunner> daemon = nullptr);

}  // namespace nanoloop::daemon
