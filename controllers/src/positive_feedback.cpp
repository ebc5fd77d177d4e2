#include "nanoloop/controllers/positive_feedback.hpp"

#include <cmath>
#include <sstream>
#include <stdexcept>

namespace nanoloop::controllers {

void PositiveFeedbackSpec::validate() const {
  const char* name = kind == PositiveFeedbackKind::kPpf ? "ppf" : "pvpf";
  auto bad = [&](const char* field, double v, const char* allowed) {
    std::ostringstream os;
    os << name << ": " << field << " = " << v << " is not allowed (" << allowed << ")";
    throw std::invalid_argument(os.str());
  };
  if (modes.empty())
    throw std::invalid_argument(std::string(name) + ": at least one --mode is needed");
  for (std::size_t i = 0; i < modes.size(); ++i) modes[i].validate(static_cast<int>(i) + 1);
  if (!std::isfinite(delay_s) || delay_s < 0) bad("delay", delay_s, "finite, >= 0");
  if (!std::isfinite(kt) || kt <= 0) bad("ct-gain (kt)", kt, "finite, > 0");
  if (!std::isfinite(n0)) bad("cd-n0", n0, "finite");
  if (!std::isfinite(n1)) bad("cd-n1", n1, "finite");
  if (kind == PositiveFeedbackKind::kPpf && n1 != 0.0)
    bad("cd-n1", n1, "0 for PPF, which feeds back position only; use pvpf for a velocity term");
  if (!std::isfinite(d1) || d1 <= 0) bad("cd-d1", d1, "finite, > 0: Cd must be a stable filter");
  if (!std::isfinite(d0) || d0 <= 0) bad("cd-d0", d0, "finite, > 0: Cd must be a stable filter");
}

PositiveFeedbackDesign design_positive_feedback(const PositiveFeedbackSpec& spec) {
  spec.validate();
  PositiveFeedbackDesign d;
  d.spec = spec;
  d.Ct = {Polynomial{spec.kt}, Polynomial{0.0, 1.0}};
  d.Cd = {Polynomial{spec.n0, spec.n1}, Polynomial{spec.d0, spec.d1, 1.0}};
  d.plant = modal_plant(spec.modes, spec.delay_s);
  return d;
}

}  // namespace nanoloop::controllers
