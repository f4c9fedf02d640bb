# CMake package of the tpcn static library (C API: include/tpcn.h, C++17 wrapper: include/tpcn.hpp).
#
#   add_subdirectory(path/to/tpcn)          # builds libtpcn.a with cargo, defines tpcn::tpcn
#   target_link_libraries(app PRIVATE tpcn::tpcn)
#
# or install it (cmake -S . -B build && cmake --build build && cmake --install build --prefix PREFIX) and use
# find_package(tpcn REQUIRED) / pkg-config tpcn. Details: docs/C_API.md.
cmake_minimum_required(VERSION 3.16)
project(tpcn VERSION 0.1.0 LANGUAGES C)

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

find_program(TPCN_CARGO cargo HINTS "$ENV{CARGO_HOME}/bin" "$ENV{HOME}/.cargo/bin")
if(NOT TPCN_CARGO)
  message(FATAL_ERROR "tpcn: cargo not found (the static library is built from Rust sources)")
endif()

set(TPCN_CARGO_TARGET_DIR "${CMAKE_CURRENT_BINARY_DIR}/cargo" CACHE PATH "cargo --target-dir for libtpcn.a")

# The Rust target of libtpcn.a follows the C toolchain. Empty when not cross-compiling: the host. When
# cross-compiling it is derived from the C compiler's target (CMAKE_C_COMPILER_TARGET, else `cc -dumpmachine`) for
# the hosted triples below; bare-metal compilers (arm-none-eabi-gcc, ...) do not name the CPU, so set it
# (-DTPCN_RUST_TARGET=thumbv7em-none-eabihf). The target must be installed: `rustup target add <triple>`.
set(TPCN_RUST_TARGET "" CACHE STRING "Rust target triple of libtpcn.a (empty: derived from the C compiler)")
if(NOT TPCN_RUST_TARGET AND CMAKE_CROSSCOMPILING)
  set(_tpcn_cc_target "${CMAKE_C_COMPILER_TARGET}")
  if(NOT _tpcn_cc_target)
    execute_process(COMMAND "${CMAKE_C_COMPILER}" -dumpmachine OUTPUT_VARIABLE _tpcn_cc_target
      OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  endif()
  # <arch>[-<vendor>]-linux-<env> -> Rust's <arch>-unknown-linux-<env>
  if(_tpcn_cc_target MATCHES "^(aarch64|x86_64|i686|riscv64|arm|armv7)(-[a-z]+)?-linux-(gnu|gnueabihf|musl)$")
    set(_tpcn_arch "${CMAKE_MATCH_1}")
    set(_tpcn_env "${CMAKE_MATCH_3}")
    if(_tpcn_arch STREQUAL "riscv64")
      set(_tpcn_arch riscv64gc)
    elseif(_tpcn_arch STREQUAL "arm" AND _tpcn_env STREQUAL "gnueabihf")
      set(_tpcn_arch armv7)
    endif()
    set(TPCN_RUST_TARGET "${_tpcn_arch}-unknown-linux-${_tpcn_env}" CACHE STRING
      "Rust target triple of libtpcn.a (empty: derived from the C compiler)" FORCE)
  else()
    message(FATAL_ERROR "tpcn: cross-compiling for '${_tpcn_cc_target}': set TPCN_RUST_TARGET to the Rust target "
      "triple (e.g. thumbv7em-none-eabihf for Cortex-M4F/M7, thumbv8m.main-none-eabihf for Cortex-M33, "
      "aarch64-unknown-none for bare-metal Cortex-A; docs/C_API.md, \"Cross-compiling\")")
  endif()
endif()

# One archive, built as a staticlib only (`cargo rustc --crate-type staticlib`: no rlib, no std; the core is no_std
# on every target and brings its own panic handler, which no input reaches).
set(TPCN_CARGO_ARGS rustc --release -p tpcn --lib --crate-type staticlib --target-dir "${TPCN_CARGO_TARGET_DIR}")
if(TPCN_RUST_TARGET)
  list(APPEND TPCN_CARGO_ARGS --target "${TPCN_RUST_TARGET}")
  set(TPCN_LIBRARY_DIR "${TPCN_CARGO_TARGET_DIR}/${TPCN_RUST_TARGET}/release")
else()
  set(TPCN_LIBRARY_DIR "${TPCN_CARGO_TARGET_DIR}/release")
endif()
set(TPCN_LIBRARY "${TPCN_LIBRARY_DIR}/${CMAKE_STATIC_LIBRARY_PREFIX}tpcn${CMAKE_STATIC_LIBRARY_SUFFIX}")
# every source of the core is a dependency (src/quant/*.rs, src/ffi/*.rs, ...)
file(GLOB_RECURSE TPCN_RUST_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/src/*.rs")

add_custom_command(
  OUTPUT "${TPCN_LIBRARY}"
  COMMAND "${TPCN_CARGO}" ${TPCN_CARGO_ARGS}
  WORKING_DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}"
  DEPENDS ${TPCN_RUST_SOURCES} "${CMAKE_CURRENT_SOURCE_DIR}/Cargo.toml" "${CMAKE_CURRENT_SOURCE_DIR}/Cargo.lock"
  COMMENT "cargo rustc --release -p tpcn --crate-type staticlib ${TPCN_RUST_TARGET} (libtpcn.a)"
  USES_TERMINAL)
add_custom_target(tpcn_cargo_build ALL DEPENDS "${TPCN_LIBRARY}")

# What a C or C++ program links besides libtpcn.a: nothing (the archive has no libc dependency; its math is the
# pure-Rust libm crate). `m` is named on hosted targets because the C API contract says `-ltpcn -lm`.
if(TPCN_RUST_TARGET MATCHES "-none" )
  set(TPCN_SYSTEM_LIBS "")
else()
  set(TPCN_SYSTEM_LIBS m)
endif()

add_library(tpcn STATIC IMPORTED GLOBAL)
set_target_properties(tpcn PROPERTIES
  IMPORTED_LOCATION "${TPCN_LIBRARY}"
  INTERFACE_INCLUDE_DIRECTORIES "${CMAKE_CURRENT_SOURCE_DIR}/include"
  INTERFACE_LINK_LIBRARIES "${TPCN_SYSTEM_LIBS}")
add_dependencies(tpcn tpcn_cargo_build)
add_library(tpcn::tpcn ALIAS tpcn)

# install: the library, both headers, the CMake package and the pkg-config file
install(FILES "${TPCN_LIBRARY}" DESTINATION "${CMAKE_INSTALL_LIBDIR}")
install(FILES include/tpcn.h include/tpcn.hpp DESTINATION "${CMAKE_INSTALL_INCLUDEDIR}")
configure_package_config_file(cmake/tpcnConfig.cmake.in "${CMAKE_CURRENT_BINARY_DIR}/tpcnConfig.cmake"
  INSTALL_DESTINATION "${CMAKE_INSTALL_LIBDIR}/cmake/tpcn"
  PATH_VARS CMAKE_INSTALL_LIBDIR CMAKE_INSTALL_INCLUDEDIR)
write_basic_package_version_file("${CMAKE_CURRENT_BINARY_DIR}/tpcnConfigVersion.cmake"
  COMPATIBILITY SameMinorVersion)
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/tpcnConfig.cmake" "${CMAKE_CURRENT_BINARY_DIR}/tpcnConfigVersion.cmake"
  DESTINATION "${CMAKE_INSTALL_LIBDIR}/cmake/tpcn")
if(TPCN_SYSTEM_LIBS)
  string(REPLACE ";" " -l" TPCN_PC_LIBS "-l${TPCN_SYSTEM_LIBS}")
else()
  set(TPCN_PC_LIBS "")
endif()
file(RELATIVE_PATH TPCN_PC_UP "/root/${CMAKE_INSTALL_LIBDIR}/pkgconfig" "/root")  # pkgconfig dir -> prefix
string(REGEX REPLACE "/$" "" TPCN_PC_UP "${TPCN_PC_UP}")
configure_file(tpcn.pc.in "${CMAKE_CURRENT_BINARY_DIR}/tpcn.pc" @ONLY)
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/tpcn.pc" DESTINATION "${CMAKE_INSTALL_LIBDIR}/pkgconfig")
