#pragma once
// The plant model file `nanoloop identify --save MODEL.json` writes and `nanoloop design
// --from-model` / `nanoloop autotune` read. One JSON object:
//   {"model": {"kind": "second-order", "plant-gain": K, "plant-w0": w0, "plant-zeta": zeta,
//              "delay": T,                                   (second-order, paper 000)
//              | "kind": "modal", "modes": [[sigma2, a1, w2], ...], "delay": tau   (paper 002)
//              | "kind": "mass", "mass": m, "delay": T,      (paper 001)
//              "std_error": {the same keys}, "rate_hz": fs, "axis": "x", ...},
//    "frf": {"freq_hz": [...], "re": [...], "im": [...], "std" or "coherence": [...]},
//    "fit": {...}, "excitation": {...}}
// The keys are the `nanoloop design` flags without their dashes. The delay includes the hold's
// T/2 of the sampled loop the model was measured in (controllers/ident/fit.hpp).
// Reading checks every field the kind needs (present, a finite number; modes: non-empty rows of
// three) and throws std::invalid_argument naming the file, the field and the value.

#include <nlohmann/json.hpp>
#include <string>
#include <string_view>
#include <vector>

#include "nanoloop/controllers/ident/fit.hpp"
#include "nanoloop/controllers/pi2d.hpp"
#include "nanoloop/controllers/pid_alpha.hpp"

namespace nanoloop::daemon {

/// "second-order", "modal", "mass".
[[nodiscard]] std::string_view model_kind_name(controllers::ident::ModelKind kind);

struct PlantModel {
  controllers::ident::ModelKind kind = controllers::ident::ModelKind::kSecondOrder;
  controllers::SecondOrderPlant second_order;  ///< kSecondOrder (delay_s = delay_s below)
  std::vector<controllers::Mode> modes;        ///< kModal
  double mass_kg = 0.0;                        ///< kMass
  double delay_s = 0.0;                        ///< every kind
  double rate_hz = 0.0;                        ///< the loop rate it was measured at; 0 if absent
  std::string axis;                            ///< empty if absent
};

/// The "model" object of a file; `source` names it in errors (the path).
[[nodiscard]] PlantModel model_from_json(const nlohmann::json& file, const std::string& source);
/// Reads and checks MODEL.json.
[[nodiscard]] PlantModel read_model_file(const std::string& path);
/// The "model" object for a fit (parameters, std_error, rate_hz, axis).
[[nodiscard]] nlohmann::json model_json(const controllers::ident::FitResult& fit, double rate_hz,
                                        const std::string& axis);

}  // namespace nanoloop::daemon
