find_package(doctest REQUIRED)

set(PIEZO_UIO_WARNINGS -Wall -Wextra -Wpedantic -Wshadow -Werror)

# Peer vectors (public test vectors of other implementations) -> generated header, when shared/ exists.
set(_peer_json "${PROJECT_SOURCE_DIR}/../shared/peer_vectors/backlash.json")
set(_gen_dir "${CMAKE_CURRENT_BINARY_DIR}/generated")
set(_peer_defs "")
find_package(Python COMPONENTS Interpreter QUIET)
if(EXISTS "${_peer_json}" AND Python_Interpreter_FOUND)
  execute_process(COMMAND "${Python_EXECUTABLE}" "${PROJECT_SOURCE_DIR}/tools/gen_cpp_vectors.py"
                          "${_peer_json}" "${_gen_dir}/backlash_vectors.hpp"
                  RESULT_VARIABLE _gen_rc)
  if(_gen_rc EQUAL 0)
    set(_peer_defs PIEZO_UIO_HAVE_PEER_VECTORS=1)
  endif()
endif()
if(NOT _peer_defs)
  message(STATUS "piezo_uio: ../shared/peer_vectors not found: the peer-vector C++ test is skipped")
endif()

add_executable(piezo_uio_tests test_main.cpp test_pi.cpp test_plant.cpp test_observer.cpp test_front_end.cpp test_everett.cpp
  test_initial_state.cpp)
target_link_libraries(piezo_uio_tests PRIVATE piezo_uio::piezo_uio doctest::doctest)
target_include_directories(piezo_uio_tests PRIVATE ${_gen_dir})
target_compile_definitions(piezo_uio_tests PRIVATE ${_peer_defs})
target_compile_options(piezo_uio_tests PRIVATE ${PIEZO_UIO_WARNINGS})
add_test(NAME piezo_uio_tests COMMAND piezo_uio_tests)

# "No heap in step()": Eigen's allocation check, which NDEBUG silently disables, so NDEBUG is removed.
add_executable(piezo_uio_nomalloc test_main.cpp test_nomalloc.cpp)
target_link_libraries(piezo_uio_nomalloc PRIVATE piezo_uio::piezo_uio doctest::doctest)
target_compile_definitions(piezo_uio_nomalloc PRIVATE EIGEN_RUNTIME_NO_MALLOC)
target_compile_options(piezo_uio_nomalloc PRIVATE ${PIEZO_UIO_WARNINGS} -UNDEBUG)
add_test(NAME piezo_uio_nomalloc COMMAND piezo_uio_nomalloc)

# The core compiles and runs without exceptions and RTTI, as in a firmware build.
add_executable(piezo_uio_noexcept test_noexcept.cpp)
target_link_libraries(piezo_uio_noexcept PRIVATE piezo_uio::piezo_uio)
target_compile_options(piezo_uio_noexcept PRIVATE ${PIEZO_UIO_WARNINGS} -fno-exceptions -fno-rtti)
add_test(NAME piezo_uio_noexcept COMMAND piezo_uio_noexcept)

# The C API (cpp/src/piezo_uio_c.h) on the host, with a hand-written parameter fixture; the C
# translation unit checks that the header is valid C. No heap: EIGEN_RUNTIME_NO_MALLOC without NDEBUG.
enable_language(C)
# One target of the C API tests (the C++ and the C translation unit) in the double build, with the
# parameter header PARAMS (a hand-written fixture in the format of export-header).
function(piezo_uio_c_api_test name params)
  add_executable(${name} test_main.cpp test_c_api.cpp test_c_api_c.c ${PROJECT_SOURCE_DIR}/cpp/src/piezo_uio_c.cpp)
  target_link_libraries(${name} PRIVATE piezo_uio::piezo_uio doctest::doctest)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/cpp/src ${CMAKE_CURRENT_SOURCE_DIR})
  target_compile_definitions(${name} PRIVATE PIEZO_UIO_DOUBLE PIEZO_UIO_MAX_CONTEXTS=2
    PIEZO_UIO_PARAMS_HEADER="${params}" EIGEN_RUNTIME_NO_MALLOC)
  target_compile_options(${name} PRIVATE $<$<COMPILE_LANGUAGE:CXX>:${PIEZO_UIO_WARNINGS} -UNDEBUG>
    $<$<COMPILE_LANGUAGE:C>:-std=c99 -Wall -Wextra -Wpedantic -Werror>)
  set_target_properties(${name} PROPERTIES LINKER_LANGUAGE CXX)
  add_test(NAME ${name} COMMAND ${name})
endfunction()
piezo_uio_c_api_test(piezo_uio_c_api_tests c_api_test_params.hpp)

# Hostile samples through the C API: 1.7e308 / 1e308 in the double build (the target above
# includes test_c_api_overflow.cpp too), 3e38 in this float build of the same fixture.
target_sources(piezo_uio_c_api_tests PRIVATE test_c_api_overflow.cpp)
add_executable(piezo_uio_c_api_float_tests test_main.cpp test_c_api_overflow.cpp ${PROJECT_SOURCE_DIR}/cpp/src/piezo_uio_c.cpp)
target_link_libraries(piezo_uio_c_api_float_tests PRIVATE piezo_uio::piezo_uio doctest::doctest)
target_include_directories(piezo_uio_c_api_float_tests PRIVATE ${PROJECT_SOURCE_DIR}/cpp/src ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(piezo_uio_c_api_float_tests PRIVATE PIEZO_UIO_MAX_CONTEXTS=2
  PIEZO_UIO_PARAMS_HEADER="c_api_test_params.hpp" EIGEN_RUNTIME_NO_MALLOC)
target_compile_options(piezo_uio_c_api_float_tests PRIVATE ${PIEZO_UIO_WARNINGS} -UNDEBUG)
add_test(NAME piezo_uio_c_api_float_tests COMMAND piezo_uio_c_api_float_tests)

# The same C API tests with a model file version 2 front end (Preisach, asymmetric PI, creep) in the
# parameter header (c_api_test_params_fe.hpp, the format of export.py with PIEZO_UIO_PARAMS_HAS_FRONT_END).
piezo_uio_c_api_test(piezo_uio_c_api_fe_tests c_api_test_params_fe.hpp)

# The same C API tests with an everett transfer (yy) beside a Preisach one (zz): c_api_test_params_ev.hpp
# (PIEZO_UIO_PARAMS_HAS_EVERETT: the Everett-function tables built by the compiler into flash).
piezo_uio_c_api_test(piezo_uio_c_api_ev_tests c_api_test_params_ev.hpp)
