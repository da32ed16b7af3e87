cmake_minimum_required(VERSION 3.25)
project(plugflow VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

# -march=native by default: the force loop is written to vectorise (AVX2 /
# AVX-512); tools/build builds on the machine that runs. OFF gives a
# portable x86-64 binary (results then differ in the last bits: the
# portable kernel uses exact 1/sqrt where AVX-512 has an estimate and Newton
# steps, see engine/simd8.hpp).
option(PLUGFLOW_NATIVE "Compile with -march=native (not portable to other CPUs)" ON)
option(PLUGFLOW_TESTS "Build the test suite" ON)

set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")
add_compile_options(-Wall -Wextra -Wpedantic -Wshadow)
# sqrt without errno (never negative here): lets the pair loops vectorise,
# changes no result.
add_compile_options(-fno-math-errno)
if(PLUGFLOW_NATIVE)
  # Full-width AVX-512 where the CPU has it (measured: the pair loops ~8% faster).
  add_compile_options(-mprefer-vector-width=512)
  # GCC 12 warns falsely inside its own AVX-512 headers (GCC bug 105593).
  add_compile_options(-Wno-maybe-uninitialized)
endif()
if(PLUGFLOW_NATIVE)
  add_compile_options(-march=native)
endif()

find_package(OpenMP REQUIRED)
# LLVM's OpenMP runtime (Debian's libomp-dev) in place of GCC's where there
# is one. GCC's runtime releases a team with a futex system call at every
# fork and every join, two a step, and a system call on these paravirtual
# VMs costs about 1 us; LLVM's waiting threads spin on a flag. The same
# binary on 2 threads under each: chute_5000 0.945, chute_20000
# 0.95-0.975, the issue's 40 x 10 chute 0.98, the small box 0.97
# (bench/README.md, session 32).
# The compiler's code is the same (-fopenmp; libomp implements GCC's
# GOMP_ entry points), and so are the results, bit for bit.
# Off, or without libomp: GCC's libgomp.
option(PLUGFLOW_LLVM_OPENMP "Link LLVM's OpenMP runtime (libomp) where there is one" ON)
add_library(plugflow_openmp INTERFACE)
set(PLUGFLOW_OPENMP_RUNTIME "GCC libgomp")
if(PLUGFLOW_LLVM_OPENMP AND CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  file(GLOB PLUGFLOW_LLVM_LIBDIRS /usr/lib/llvm-*/lib)
  find_library(PLUGFLOW_LIBOMP NAMES omp HINTS ${PLUGFLOW_LLVM_LIBDIRS})
endif()
if(PLUGFLOW_LLVM_OPENMP AND PLUGFLOW_LIBOMP)
  find_package(Threads REQUIRED)
  target_compile_options(plugflow_openmp INTERFACE $<$<COMPILE_LANGUAGE:CXX>:${OpenMP_CXX_FLAGS}>)
  target_link_libraries(plugflow_openmp INTERFACE ${PLUGFLOW_LIBOMP} Threads::Threads)
  set(PLUGFLOW_OPENMP_RUNTIME "LLVM libomp (${PLUGFLOW_LIBOMP})")
else()
  target_link_libraries(plugflow_openmp INTERFACE OpenMP::OpenMP_CXX)
endif()
message(STATUS "plugflow: OpenMP runtime ${PLUGFLOW_OPENMP_RUNTIME}")
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(HDF5 REQUIRED COMPONENTS C)
# HDF5 from its static archive where there is one (Debian's libhdf5-dev
# ships it): the shared library needs libcurl, OpenSSL, GnuTLS and Kerberos
# for its S3 driver, which plugflow never uses, and loading them costs every
# run 6 MB resident, 50 B per grain on the 125000-grain slab
# (bench/README.md, session 16). The archive's objects that plugflow calls
# need none of them; --as-needed keeps the ones HDF5 lists from being
# loaded for nothing. Off: the shared library.
option(PLUGFLOW_STATIC_HDF5 "Link HDF5's static archive where there is one" ON)
set(PLUGFLOW_HDF5_LIBRARIES ${HDF5_C_LIBRARIES})
set(PLUGFLOW_HDF5_STATIC OFF)
if(PLUGFLOW_STATIC_HDF5)
  set(PLUGFLOW_HDF5_LIBRARIES)
  foreach(lib IN LISTS HDF5_C_LIBRARIES)
    get_filename_component(dir "${lib}" DIRECTORY)
    if(lib MATCHES "/libhdf5(_serial)?\\.so$" AND EXISTS "${dir}/libhdf5.a")
      list(APPEND PLUGFLOW_HDF5_LIBRARIES "${dir}/libhdf5.a")
      set(PLUGFLOW_HDF5_STATIC ON)
    else()
      list(APPEND PLUGFLOW_HDF5_LIBRARIES "${lib}")
    endif()
  endforeach()
endif()
message(STATUS "plugflow: HDF5 ${HDF5_VERSION}, static archive: ${PLUGFLOW_HDF5_STATIC}")
find_package(cereal REQUIRED)
find_package(tomlplusplus REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json REQUIRED)

add_subdirectory(engine)
add_subdirectory(io)
add_subdirectory(analysis)
add_subdirectory(cli)
add_subdirectory(bench)

if(PLUGFLOW_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
