# Toolchain file: aarch64 Linux with Debian's cross compilers (apt-get install gcc-aarch64-linux-gnu
# g++-aarch64-linux-gnu). With it the tpcn CMake package builds libtpcn.a for aarch64-unknown-linux-gnu (derived
# from the compiler; `rustup target add aarch64-unknown-linux-gnu`). Used by ffi_tests/cross_check.sh.
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR aarch64)
set(CMAKE_C_COMPILER aarch64-linux-gnu-gcc)
set(CMAKE_CXX_COMPILER aarch64-linux-gnu-g++)
set(CMAKE_FIND_ROOT_PATH /usr/aarch64-linux-gnu)
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
# how to run what it builds (CMAKE_CROSSCOMPILING_EMULATOR: ctest, add_custom_command with the target's name)
set(CMAKE_CROSSCOMPILING_EMULATOR qemu-aarch64 -L /usr/aarch64-linux-gnu)
