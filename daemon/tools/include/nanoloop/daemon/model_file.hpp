#pragma once
// The plant model file: what `nanoloop identify --save MODEL.json` writes and `nanoloop design
// --from-model MODEL.json` reads (README "Identify the plant"). JSON, one object:
//
//   {
//     "kind": "second-order" | "modal" | "mass",
//     second-order:  "plant-gain": K, "plant-w0": w0 [rad/s], "plant-zeta": zeta, "delay": T [s]
//                    (paper 000: P(s) = K w0 / (s^2 + 2 zeta w0 s + w0^2) e^{-T s})
//     modal:         "modes": [[sigma2, a1, w2], ...], "delay": tau [s]
//                    (paper 002 eq (15): P(s) = e^{-tau s} sum sigma2 / (s^2 + a1 s + w2))
//     mass:          "mass": m [kg or the unit of output/(input s^2)], "delay": T [s]
//                    (paper 001: P(s) = e^{-T s} / (m s^2))
//     "std_error": {the same keys, each parameter's standard error},
//     "axis": "x", "rate_hz": 20000,
//     "units": {"input": "A", "output": "rad"},
//     "delay_includes_hold": true, "note": "..."   (the fitted delay includes the hold's T/2)
//     "frf": {"freq_hz": [...], "re": [...], "im": [...]}   (identify --save: the measured
//            plant response the model was fitted to; the dashboard draws it)
//   }
//
// The keys are the design flags' and config keys' names, so the numbers can be typed into a
// config as they are. model_from_json() also takes the whole `nanoloop identify --json` output
// (it reads its "model" member).

#include <array>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace nanoloop::daemon {

enum class PlantModelKind { kSecondOrder, kModal, kMass };

/// "second-order", "modal", "mass".
[[nodiscard]] std::string to_string(PlantModelKind k);

struct ModelFile {
  PlantModelKind kind = PlantModelKind::kSecondOrder;
  // second-order
  double plant_gain = 0.0, plant_w0 = 0.0, plant_zeta = 0.0;
  // modal: {sigma2, a1, w2} per mode, ascending w2
  std::vector<std::array<double, 3>> modes;
  // mass
  double mass = 0.0;
  double delay = 0.0;  ///< [s], every kind; includes the sampled loop's hold T/2 when measured
  /// Standard errors of the same parameters (0 where not known).
  double plant_gain_std = 0.0, plant_w0_std = 0.0, plant_zeta_std = 0.0;
  std::vector<std::array<double, 3>> modes_std;
  double mass_std = 0.0;
  double delay_std = 0.0;
  // where it came from
  std::string axis;
  double rate_hz = 0.0;  ///< the loop rate of the measurement (0: unknown)
  std::string input_unit, output_unit;
  bool delay_includes_hold = true;
};

[[nodiscard]] nlohmann::json to_json(const ModelFile& m);
/// Throws std::invalid_argument naming `source`, the key, the value and what is allowed.
[[nodiscard]] ModelFile model_from_json(const nlohmann::json& j,
                                        const std::string& source = "model");
/// extra: more members for the file's object (identify --save: "frf", the measured response,
/// which the dashboard overlays; model_from_json ignores them).
void write_model_file(const ModelFile& m, const std::string& path,
                      const nlohmann::json& extra = nlohmann::json::object());
/// Reads and checks the file (std::invalid_argument / std::runtime_error naming the path).
[[nodiscard]] ModelFile read_model_file(const std::string& path);

}  // namespace nanoloop::daemon
