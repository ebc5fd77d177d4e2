// The RT side of the identification excitation (excitation.hpp): noexcept, no allocation.
#include "nanoloop/daemon/excitation.hpp"

namespace nanoloop::daemon {

std::string_view to_string(ExcitationPoint p) noexcept {
  switch (p) {
    case ExcitationPoint::kPlantInput:
      return "plant-input";
    case ExcitationPoint::kReference:
      return "reference";
    case ExcitationPoint::kOpenLoop:
      return "open-loop";
  }
  return "?";
}

std::string_view to_string(ExcitationSource s) noexcept {
  switch (s) {
    case ExcitationSource::kNone:
      return "none";
    case ExcitationSource::kTable:
      return "table";
    case ExcitationSource::kSteppedSine:
      return "stepped-sine";
    case ExcitationSource::kLogChirp:
      return "chirp";
    case ExcitationSource::kPrbs:
      return "prbs";
  }
  return "?";
}

Excitation Excitation::from_table(const double* table, std::size_t size, std::uint64_t cycles,
                                  ExcitationPoint point, std::uint32_t fade_cycles) noexcept {
  Excitation e;
  e.source = ExcitationSource::kTable;
  e.point = point;
  e.table = table;
  e.table_size = size;
  e.cycles = cycles;
  e.fade_cycles = fade_cycles;
  return e;
}

Excitation Excitation::from_stepped_sine(const controllers::ident::SteppedSineGenerator& g,
                                         ExcitationPoint point,
                                         std::uint32_t fade_cycles) noexcept {
  Excitation e;
  e.source = ExcitationSource::kSteppedSine;
  e.point = point;
  e.stepped = &g;
  e.fade_cycles = fade_cycles;
  return e;
}

Excitation Excitation::from_chirp(const controllers::ident::LogChirpGenerator& g,
                                  ExcitationPoint point, std::uint32_t fade_cycles) noexcept {
  Excitation e;
  e.source = ExcitationSource::kLogChirp;
  e.point = point;
  e.chirp = g;
  e.fade_cycles = fade_cycles;
  return e;
}

Excitation Excitation::from_prbs(const controllers::ident::PrbsGenerator& g, std::uint64_t cycles,
                                 ExcitationPoint point, std::uint32_t fade_cycles) noexcept {
  Excitation e;
  e.source = ExcitationSource::kPrbs;
  e.point = point;
  e.prbs = g;
  e.cycles = cycles;
  e.fade_cycles = fade_cycles;
  return e;
}

std::uint64_t Excitation::length() const noexcept {
  if (cycles > 0) return cycles;
  switch (source) {
    case ExcitationSource::kSteppedSine: {
      if (stepped == nullptr) return 0;
      std::uint64_t total = 0;
      const int count =
          std::clamp(stepped->step_count, 0, controllers::ident::kMaxSteppedSineSteps);
      for (int i = 0; i < count; ++i) {
        const long l = stepped->steps[static_cast<std::size_t>(i)].length;
        if (l > 0) total += static_cast<std::uint64_t>(l);
      }
      return total;
    }
    case ExcitationSource::kLogChirp:
      return chirp.samples > 0 ? static_cast<std::uint64_t>(chirp.samples) : 0U;
    default:
      return 0;
  }
}

bool Excitation::valid() const noexcept {
  switch (source) {
    case ExcitationSource::kNone:
      return false;
    case ExcitationSource::kTable:
      if (table == nullptr || table_size == 0) return false;
      break;
    case ExcitationSource::kSteppedSine:
      if (stepped == nullptr || stepped->step_count < 0 ||
          stepped->step_count > controllers::ident::kMaxSteppedSineSteps)
        return false;
      break;
    case ExcitationSource::kLogChirp:
      break;
    case ExcitationSource::kPrbs:
      if (prbs.order < controllers::ident::kMinPrbsOrder ||
          prbs.order > controllers::ident::kMaxPrbsOrder || prbs.divider < 1)
        return false;
      break;
  }
  switch (point) {
    case ExcitationPoint::kPlantInput:
    case ExcitationPoint::kReference:
    case ExcitationPoint::kOpenLoop:
      break;
    default:
      return false;
  }
  return length() > 0;
}

bool ExcitationPlayer::start(const Excitation& e) noexcept {
  if (engaged() || !e.valid()) return false;
  e_ = e;
  if (e_.fade_cycles == 0) e_.fade_cycles = 1;
  switch (e_.source) {
    case ExcitationSource::kSteppedSine:
      stepped_ = *e_.stepped;
      stepped_.reset();
      break;
    case ExcitationSource::kLogChirp:
      e_.chirp.reset();
      break;
    case ExcitationSource::kPrbs:
      e_.prbs.reset();
      break;
    default:
      break;
  }
  length_ = e_.length();
  n_ = 0;
  fade_k_ = 0;
  last_active_ = false;
  last_index_ = 0;
  phase_ = Phase::kPlaying;
  return true;
}

void ExcitationPlayer::stop() noexcept {
  if (phase_ != Phase::kPlaying) return;
  phase_ = Phase::kFading;
  fade_k_ = 0;
}

double ExcitationPlayer::source_next() noexcept {
  switch (e_.source) {
    case ExcitationSource::kTable:
      return e_.table[n_ % e_.table_size];
    case ExcitationSource::kSteppedSine:
      return stepped_.next();
    case ExcitationSource::kLogChirp:
      return e_.chirp.next();
    case ExcitationSource::kPrbs:
      return e_.prbs.next();
    case ExcitationSource::kNone:
      break;
  }
  return 0.0;
}

double ExcitationPlayer::next() noexcept {
  last_active_ = false;
  if (phase_ == Phase::kIdle) return 0.0;
  if (phase_ == Phase::kPlaying && n_ >= length_) {  // the run is over: fade out what follows
    phase_ = Phase::kFading;
    fade_k_ = 0;
  }
  const double v = source_next();
  const std::uint64_t index = n_++;
  if (phase_ == Phase::kPlaying) {
    last_active_ = true;
    last_index_ = index;
    return v;
  }
  ++fade_k_;
  const double gain = 1.0 - static_cast<double>(fade_k_) / static_cast<double>(e_.fade_cycles);
  if (fade_k_ >= e_.fade_cycles) phase_ = Phase::kIdle;
  return fade_k_ >= e_.fade_cycles ? 0.0 : v * gain;
}

}  // namespace nanoloop::daemon
