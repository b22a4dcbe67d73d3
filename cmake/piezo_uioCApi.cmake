# piezo_uio_add_c_api(<target> HEADER <observer_params.hpp> [MAX_CONTEXTS <n>])
#
# A static library <target> with the C API (piezo_uio_c.h, piezo_uio_c.cpp) compiled for one exported
# observer: HEADER is the file written by `piezo-uio export-header ... -o observer_params.hpp`, any model
# (pi / api / preisach / everett front ends, with or without creep). Its scalar (--scalar float or
# double) is read from the header: PIEZO_UIO_DOUBLE is set (PUBLIC, so piezo_uio_real matches) for a
# double header. MAX_CONTEXTS sets PIEZO_UIO_MAX_CONTEXTS (default 1). Compiled without exceptions and
# RTTI; link <target> and include "piezo_uio_c.h" from C or C++.
#
# Comes with find_package(piezo_uio) (the installed package, wheel or `cmake --install`) and with the
# source tree (add_subdirectory); the C API sources are the package's, no checkout needed.
include_guard(GLOBAL)

function(piezo_uio_add_c_api target)
  cmake_parse_arguments(PARSE_ARGV 1 ARG "" "HEADER;MAX_CONTEXTS" "")
  if(ARG_UNPARSED_ARGUMENTS)
    message(FATAL_ERROR "piezo_uio_add_c_api: unknown arguments ${ARG_UNPARSED_ARGUMENTS}")
  endif()
  if(NOT ARG_HEADER)
    message(FATAL_ERROR "piezo_uio_add_c_api(${target}): HEADER <file from piezo-uio export-header> is required")
  endif()
  get_filename_component(_header "${ARG_HEADER}" ABSOLUTE)
  if(NOT EXISTS "${_header}")
    message(FATAL_ERROR "piezo_uio_add_c_api(${target}): no header ${_header} (piezo-uio export-header OBS -o ${ARG_HEADER})")
  endif()
  file(STRINGS "${_header}" _scalar REGEX "^using Scalar = (float|double);")
  if(_scalar MATCHES "double")
    set(_double ON)
  elseif(_scalar MATCHES "float")
    set(_double OFF)
  else()
    message(FATAL_ERROR "piezo_uio_add_c_api(${target}): ${_header} is not a header of piezo-uio export-header (no Scalar)")
  endif()
  if(NOT ARG_MAX_CONTEXTS)
    set(ARG_MAX_CONTEXTS 1)
  endif()
  get_property(_src GLOBAL PROPERTY PIEZO_UIO_C_API_DIR)
  get_filename_component(_dir "${_header}" DIRECTORY)
  get_filename_component(_name "${_header}" NAME)

  add_library(${target} STATIC "${_src}/piezo_uio_c.cpp" "${_src}/piezo_uio_c.h")
  target_link_libraries(${target} PUBLIC piezo_uio::piezo_uio)
  target_include_directories(${target} PUBLIC "${_src}" PRIVATE "${_dir}")
  target_compile_definitions(${target} PRIVATE PIEZO_UIO_PARAMS_HEADER="${_name}"
    PIEZO_UIO_MAX_CONTEXTS=${ARG_MAX_CONTEXTS} PUBLIC $<$<BOOL:${_double}>:PIEZO_UIO_DOUBLE>)
  if(NOT MSVC)
    target_compile_options(${target} PRIVATE $<$<COMPILE_LANGUAGE:CXX>:-fno-exceptions -fno-rtti>)
  endif()
  set_target_properties(${target} PROPERTIES LINKER_LANGUAGE CXX)
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS "${_header}")  # (its scalar)
endfunction()
