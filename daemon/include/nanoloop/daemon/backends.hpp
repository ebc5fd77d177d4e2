#pragma once
// Every backend nanoloop can run on, by the name a configuration's backend.type uses:
// "sim" (hal/), "socketcan" and "comedi" (drivers/). The daemon wires them; hal and drivers do
// not know of each other.

#include "nanoloop/hal/registry.hpp"

namespace nanoloop::daemon {

[[nodiscard]] hal::BackendRegistry backend_registry();

}  // namespace nanoloop::daemon
