#pragma once
// `nanoloop autotune AXIS --config FILE --method M --excitation SPEC [targets]` (autotune.hpp).

#include <CLI/CLI.hpp>

namespace nanoloop::daemon {

void add_autotune_command(CLI::App& app);

}  // namespace nanoloop::daemon
