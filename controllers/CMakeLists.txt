# Pure maths: design rules from the papers, analysis, discretization, runtime blocks.
add_library(nanoloop_controllers STATIC
  src/polynomial.cpp
  src/transfer_function.cpp
  src/state_space.cpp
  src/pid_alpha.cpp
  src/pi2d.cpp
  src/damping_injection.cpp
  src/positive_feedback.cpp
  src/analysis.cpp
  src/discrete.cpp
  src/runtime_controller.cpp
  src/sampled_loop.cpp
  src/filters.cpp
)
target_include_directories(nanoloop_controllers PUBLIC include)
target_link_libraries(nanoloop_controllers PUBLIC Eigen3::Eigen PRIVATE nanoloop_warnings)
add_library(nanoloop::controllers ALIAS nanoloop_controllers)

# Identification maths: excitation design (multisine, stepped sine, log chirp, PRBS), frequency
# response estimation (periodic averaging, closed loop, Welch H1 with coherence) and model fits
# (second order + delay, modal sum + delay, mass + delay). Pure maths like the rest of
# controllers/; FFTW for the transforms, Eigen's Levenberg-Marquardt for the fits.
find_package(PkgConfig REQUIRED)
pkg_check_modules(FFTW3 REQUIRED IMPORTED_TARGET fftw3)
add_library(nanoloop_ident STATIC
  src/ident/fft.cpp
  src/ident/excitation.cpp
  src/ident/frf.cpp
  src/ident/fit.cpp
  src/ident/learning.cpp
  src/ident/inversion.cpp
)
target_include_directories(nanoloop_ident PUBLIC include)
target_link_libraries(nanoloop_ident PUBLIC nanoloop::controllers Eigen3::Eigen
  PRIVATE PkgConfig::FFTW3 nanoloop_warnings)
add_library(nanoloop::ident ALIAS nanoloop_ident)
