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
set(TPCN_LIBRARY "${TPCN_CARGO_TARGET_DIR}/release/${CMAKE_STATIC_LIBRARY_PREFIX}tpcn${CMAKE_STATIC_LIBRARY_SUFFIX}")
file(GLOB TPCN_RUST_SOURCES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/src/*.rs")

add_custom_command(
  OUTPUT "${TPCN_LIBRARY}"
  COMMAND "${TPCN_CARGO}" build --release -p tpcn --features std --target-dir "${TPCN_CARGO_TARGET_DIR}"
  WORKING_DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}"
  DEPENDS ${TPCN_RUST_SOURCES} "${CMAKE_CURRENT_SOURCE_DIR}/Cargo.toml" "${CMAKE_CURRENT_SOURCE_DIR}/Cargo.lock"
  COMMENT "cargo build --release -p tpcn --features std (libtpcn.a)"
  USES_TERMINAL)
add_custom_target(tpcn_cargo_build ALL DEPENDS "${TPCN_LIBRARY}")

# What a C or C++ program links besides libtpcn.a: on glibc >= 2.34 nothing else is needed (measured with gcc 12 /
# glibc 2.36; libm is named because the C API contract says `-ltpcn -lm`); older glibc needs libpthread and libdl.
set(TPCN_SYSTEM_LIBS m)
if(CMAKE_DL_LIBS)
  list(APPEND TPCN_SYSTEM_LIBS ${CMAKE_DL_LIBS})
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
string(REPLACE ";" " -l" TPCN_PC_LIBS "-l${TPCN_SYSTEM_LIBS}")
file(RELATIVE_PATH TPCN_PC_UP "/root/${CMAKE_INSTALL_LIBDIR}/pkgconfig" "/root")  # pkgconfig dir -> prefix
string(REGEX REPLACE "/$" "" TPCN_PC_UP "${TPCN_PC_UP}")
configure_file(tpcn.pc.in "${CMAKE_CURRENT_BINARY_DIR}/tpcn.pc" @ONLY)
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/tpcn.pc" DESTINATION "${CMAKE_INSTALL_LIBDIR}/pkgconfig")
