cmake_minimum_required(VERSION 3.18)
project(piezo_uio VERSION 0.1.0 LANGUAGES CXX)

# ---------------------------------------------------------------------------------------------------
# Eigen 3.4, found in this order: an explicit Eigen3_DIR, the system package (Debian libeigen3-dev),
# the cmeel-eigen wheel (a build requirement of the Python package, so a fresh machine with only PyPI
# builds too). pip's isolated build environment puts its requirements on sys.path (an overlay), not in
# the interpreter's purelib: every sys.path entry is searched for cmeel.prefix.
# PIEZO_UIO_SYSTEM_EIGEN=OFF skips the system package (CI checks the bare-machine path with it).
# ---------------------------------------------------------------------------------------------------
option(PIEZO_UIO_SYSTEM_EIGEN "Look for Eigen in the system (and Eigen3_DIR) before cmeel-eigen" ON)
if(PIEZO_UIO_SYSTEM_EIGEN)
  find_package(Eigen3 3.4 QUIET NO_MODULE)
endif()
if(NOT Eigen3_FOUND)
  find_package(Python COMPONENTS Interpreter QUIET)
  if(Python_Interpreter_FOUND)
    execute_process(
      COMMAND "${Python_EXECUTABLE}" -c
              "import os, sys, sysconfig; c = [os.path.join(p, 'cmeel.prefix') for p in sys.path + [sysconfig.get_paths()['purelib']] if p]; print(next((d for d in c if os.path.isdir(d)), ''))"
      OUTPUT_VARIABLE _cmeel_prefix OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
    if(_cmeel_prefix AND EXISTS "${_cmeel_prefix}")
      find_package(Eigen3 3.4 NO_MODULE PATHS "${_cmeel_prefix}" NO_DEFAULT_PATH)
    endif()
  endif()
endif()
if(NOT Eigen3_FOUND)
  message(FATAL_ERROR "piezo_uio needs Eigen 3.4: set Eigen3_DIR, install libeigen3-dev, or pip install cmeel-eigen")
endif()
message(STATUS "piezo_uio: Eigen ${Eigen3_VERSION} from ${Eigen3_DIR}")

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

# Where the headers and the CMake package go: the usual prefix layout for `cmake --install`; inside the
# Python package when scikit-build-core builds the wheel (piezo_uio/include, piezo_uio/share/cmake/piezo_uio),
# so that piezo_uio.get_include() and piezo_uio.get_cmake_dir() point at them.
# The C API's sources (piezo_uio_c.h, piezo_uio_c.cpp, and piezo_uio_fmi2.c, its FMI 2.0 interface for
# export-fmu) go beside them (piezo_uio/c_api in the wheel, <datadir>/piezo_uio/c_api otherwise), compiled
# by piezo_uio_add_c_api (cmake/piezo_uioCApi.cmake).
if(SKBUILD)
  set(PIEZO_UIO_INSTALL_INCLUDEDIR piezo_uio/include)
  set(PIEZO_UIO_INSTALL_CMAKEDIR piezo_uio/share/cmake/piezo_uio)
  set(PIEZO_UIO_INSTALL_CAPIDIR piezo_uio/c_api)
else()
  set(PIEZO_UIO_INSTALL_INCLUDEDIR ${CMAKE_INSTALL_INCLUDEDIR})
  set(PIEZO_UIO_INSTALL_CMAKEDIR ${CMAKE_INSTALL_DATADIR}/piezo_uio/cmake)
  set(PIEZO_UIO_INSTALL_CAPIDIR ${CMAKE_INSTALL_DATADIR}/piezo_uio/c_api)
endif()

# ---------------------------------------------------------------------------------------------------
# The header-only core
# ---------------------------------------------------------------------------------------------------
add_library(piezo_uio INTERFACE)
add_library(piezo_uio::piezo_uio ALIAS piezo_uio)
target_include_directories(piezo_uio INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/cpp/include>
  $<INSTALL_INTERFACE:${PIEZO_UIO_INSTALL_INCLUDEDIR}>)
target_link_libraries(piezo_uio INTERFACE Eigen3::Eigen)
target_compile_features(piezo_uio INTERFACE cxx_std_17)
# piezo_uio_add_c_api(<target> HEADER <observer_params.hpp>): the C API for one exported observer
set_property(GLOBAL PROPERTY PIEZO_UIO_C_API_DIR "${CMAKE_CURRENT_SOURCE_DIR}/cpp/src")
include(cmake/piezo_uioCApi.cmake)

set(_top_level OFF)
if(CMAKE_CURRENT_SOURCE_DIR STREQUAL CMAKE_SOURCE_DIR)
  set(_top_level ON)
endif()

# ---------------------------------------------------------------------------------------------------
# Install and export: find_package(piezo_uio) works after `cmake --install`, and from a pip-installed
# wheel with -DCMAKE_PREFIX_PATH=$(python -c "import piezo_uio; print(piezo_uio.get_cmake_dir())")
# ---------------------------------------------------------------------------------------------------
install(DIRECTORY cpp/include/piezo_uio DESTINATION ${PIEZO_UIO_INSTALL_INCLUDEDIR})
install(TARGETS piezo_uio EXPORT piezo_uioTargets)
install(EXPORT piezo_uioTargets NAMESPACE piezo_uio:: DESTINATION ${PIEZO_UIO_INSTALL_CMAKEDIR})
install(FILES cpp/src/piezo_uio_c.h cpp/src/piezo_uio_c.cpp cpp/src/piezo_uio_fmi2.c DESTINATION ${PIEZO_UIO_INSTALL_CAPIDIR})
install(FILES cmake/piezo_uioCApi.cmake DESTINATION ${PIEZO_UIO_INSTALL_CMAKEDIR})
configure_package_config_file(cmake/piezo_uioConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/piezo_uioConfig.cmake
  INSTALL_DESTINATION ${PIEZO_UIO_INSTALL_CMAKEDIR}
  PATH_VARS PIEZO_UIO_INSTALL_CAPIDIR)
# Header-only and architecture-independent: one install serves any compiler target.
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/piezo_uioConfigVersion.cmake
  COMPATIBILITY SameMinorVersion ARCH_INDEPENDENT)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/piezo_uioConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/piezo_uioConfigVersion.cmake
  DESTINATION ${PIEZO_UIO_INSTALL_CMAKEDIR})

if(SKBUILD)
  # -------------------------------------------------------------------------------------------------
  # The Python extension piezo_uio._core (built by scikit-build-core)
  # -------------------------------------------------------------------------------------------------
  find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 CONFIG REQUIRED)
  pybind11_add_module(_core MODULE bindings/module.cpp bindings/estimation.cpp bindings/log_kernels.cpp
                      bindings/fit_kernels.cpp)
  target_link_libraries(_core PRIVATE piezo_uio::piezo_uio)
  target_compile_definitions(_core PRIVATE PIEZO_UIO_VERSION="${PROJECT_VERSION}")
  # The module is compiled on the machine that installs it (pip install .): use its vector unit (the
  # step is multiply-add bound: AVX2/FMA halves it against SSE2). For a portable wheel:
  #   pip wheel . -C cmake.define.PIEZO_UIO_NATIVE=OFF
  option(PIEZO_UIO_NATIVE "Compile the Python extension for the building machine's CPU (-march=native)" ON)
  if(PIEZO_UIO_NATIVE)
    include(CheckCXXCompilerFlag)
    check_cxx_compiler_flag(-march=native PIEZO_UIO_HAS_MARCH_NATIVE)
    if(PIEZO_UIO_HAS_MARCH_NATIVE)
      target_compile_options(_core PRIVATE -march=native)
    endif()
  endif()
  install(TARGETS _core DESTINATION piezo_uio)
  return()
endif()

# ---------------------------------------------------------------------------------------------------
# C++ tests (top level only), warnings as errors
# ---------------------------------------------------------------------------------------------------
option(PIEZO_UIO_BUILD_TESTS "Build the C++ tests" ${_top_level})
if(PIEZO_UIO_BUILD_TESTS)
  enable_testing()
  add_subdirectory(cpp/tests)
endif()

# ---------------------------------------------------------------------------------------------------
# The C API for one exported observer, the replay and the benchmark (cpp/src; off by default: needs a
# header from `piezo-uio export-header`, see cpp/src/CMakeLists.txt)
# ---------------------------------------------------------------------------------------------------
option(PIEZO_UIO_BUILD_C_API "Build the C API, replay and benchmark of cpp/src (needs PIEZO_UIO_PARAMS_HEADER)" OFF)
if(PIEZO_UIO_BUILD_C_API)
  add_subdirectory(cpp/src)
endif()
