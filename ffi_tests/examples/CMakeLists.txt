# The planner example as an application would build it: the tpcn package by add_subdirectory, the planner linked to
# tpcn::tpcn. Cross-compiles with a toolchain file (ffi_tests/cross_check.sh: aarch64 under qemu-aarch64).
cmake_minimum_required(VERSION 3.16)
project(tpcn_planner CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
add_subdirectory(../.. tpcn)
add_executable(planner planner.cpp)
target_compile_options(planner PRIVATE -Wall -Wextra -Werror)
target_link_libraries(planner PRIVATE tpcn::tpcn)
