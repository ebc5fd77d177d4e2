#pragma once
// The seam between the comedi backend and comedilib: every comedilib call the backend makes to
// the device goes through this table of plain function pointers. By default each entry is the
// real comedilib function; tests hand the backend a table whose entries answer from a scripted
// device (samples, short reads, errors, a missing /dev/comedi0), so open()'s checks and the
// cycle's fault paths run without a kernel driver.
//
// What is not in the table: the conversions (comedi_to_phys, comedi_from_phys,
// comedi_to_physical, comedi_from_physical). They are pure arithmetic on a comedi_range or a
// comedi_polynomial_t, need no device, and the backend always calls the real ones, so the tests
// check the numbers comedilib itself produces.
//
// Plain function pointers rather than std::function: a call on the cycle path is one indirect
// call, nothing is captured, nothing allocates. A scripted table keeps its state behind the
// comedi_t pointer its open() returns (comedi_t is opaque to the backend).

#include <comedilib.h>

namespace nanoloop::drivers::daq {

struct ComediCalls {
  // --- device ---------------------------------------------------------------------------
  comedi_t* (*open)(const char* path) = &::comedi_open;
  int (*close)(comedi_t* dev) = &::comedi_close;
  /// comedilib's error number after a failed call (errno values for system errors).
  int (*last_error)() = &::comedi_errno;
  const char* (*strerror)(int error) = &::comedi_strerror;
  const char* (*get_driver_name)(comedi_t* dev) = &::comedi_get_driver_name;
  const char* (*get_board_name)(comedi_t* dev) = &::comedi_get_board_name;

  // --- what the device reports (open() checks every channel against these) ---------------
  int (*get_n_subdevices)(comedi_t* dev) = &::comedi_get_n_subdevices;
  int (*get_subdevice_type)(comedi_t* dev, unsigned subdevice) = &::comedi_get_subdevice_type;
  int (*get_subdevice_flags)(comedi_t* dev, unsigned subdevice) = &::comedi_get_subdevice_flags;
  int (*get_n_channels)(comedi_t* dev, unsigned subdevice) = &::comedi_get_n_channels;
  int (*get_n_ranges)(comedi_t* dev, unsigned subdevice, unsigned channel) = &::comedi_get_n_ranges;
  comedi_range* (*get_range)(comedi_t* dev, unsigned subdevice, unsigned channel,
                             unsigned range) = &::comedi_get_range;
  lsampl_t (*get_maxdata)(comedi_t* dev, unsigned subdevice,
                          unsigned channel) = &::comedi_get_maxdata;
  /// Direction of one line of a digital I/O (COMEDI_SUBD_DIO) subdevice: COMEDI_INPUT/OUTPUT.
  int (*dio_config)(comedi_t* dev, unsigned subdevice, unsigned channel,
                    unsigned direction) = &::comedi_dio_config;

  // --- calibration (open() only) -----------------------------------------------------------
  /// malloc'ed path (the backend free()s it) or nullptr.
  char* (*get_default_calibration_path)(comedi_t* dev) = &::comedi_get_default_calibration_path;
  comedi_calibration_t* (*parse_calibration_file)(const char* path) =
      &::comedi_parse_calibration_file;
  void (*cleanup_calibration)(comedi_calibration_t* calibration) = &::comedi_cleanup_calibration;
  int (*get_softcal_converter)(unsigned subdevice, unsigned channel, unsigned range,
                               enum comedi_conversion_direction direction,
                               const comedi_calibration_t* calibration,
                               comedi_polynomial_t* converter) = &::comedi_get_softcal_converter;
  int (*get_hardcal_converter)(comedi_t* dev, unsigned subdevice, unsigned channel, unsigned range,
                               enum comedi_conversion_direction direction,
                               comedi_polynomial_t* converter) = &::comedi_get_hardcal_converter;

  // --- the cycle -------------------------------------------------------------------------
  /// Number of instructions completed, or -1 when the first one already failed.
  int (*do_insnlist)(comedi_t* dev, comedi_insnlist* list) = &::comedi_do_insnlist;
};

}  // namespace nanoloop::drivers::daq
