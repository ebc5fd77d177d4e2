# Identification maths (controllers/ident). Truth data come from hal's plant models (the ones
# the simulator runs), so these tests link nanoloop::hal as well.
set(ident_tests
  test_excitation.cpp
  test_frf.cpp
  test_fit.cpp
  test_learning.cpp
  test_inversion.cpp
)
foreach(src ${ident_tests})
  get_filename_component(name ${src} NAME_WE)
  string(REGEX REPLACE "^test_" "" thing ${name})
  nanoloop_add_test(ident_test_${thing} SOURCES ${src} LIBS nanoloop::ident nanoloop::hal_sim)
endforeach()
# The generators' RT promise (next() never allocates) counts heap use with the shared counter.
target_link_libraries(ident_test_excitation PRIVATE nanoloop::alloc_counter)
