#include "nanoloop/daemon/backends.hpp"

#include "nanoloop/drivers/can/socketcan_backend.hpp"
#include "nanoloop/drivers/daq/comedi_backend.hpp"

namespace nanoloop::daemon {

hal::BackendRegistry backend_registry() {
  hal::BackendRegistry r = hal::BackendRegistry::with_builtin_backends();
  drivers::can::add_can_backend(r);
  drivers::daq::add_comedi_backend(r);
  return r;
}

}  // namespace nanoloop::daemon
