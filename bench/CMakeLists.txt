# Benchmarks: programs that print a table; scripts beside them run them.
add_executable(checkpoint_speed checkpoint_speed.cpp)
target_link_libraries(checkpoint_speed PRIVATE plugflow_io)
add_executable(make_synthetic_dump make_synthetic_dump.cpp)
target_link_libraries(make_synthetic_dump PRIVATE plugflow_io)
add_executable(head_on head_on.cpp)
target_link_libraries(head_on PRIVATE plugflow_engine)
add_executable(machine_peak machine_peak.cpp)
target_link_libraries(machine_peak PRIVATE plugflow_openmp)  # the triad on 2 threads
add_executable(core_to_core core_to_core.cpp)
find_package(Threads REQUIRED)
target_link_libraries(core_to_core PRIVATE Threads::Threads)
target_compile_options(machine_peak PRIVATE -Wno-uninitialized)  # GCC 12 header false positive in _mm512_reduce_add_pd
# kernel_ab: this tree's force kernel against another tree's, in one process
# (bench/kernel_ab.cpp). Configure with -DPLUGFLOW_AB_DIR=/path/to/other/tree.
set(PLUGFLOW_AB_DIR "" CACHE PATH "another plugflow tree whose engine/force_loop.cpp bench/kernel_ab runs as B")
# tools/check turns this on: kernel_ab against this tree's own kernel (an
# A/A run), built and tested with the suite, so that the bench keeps
# building and B's renamed copy of the kernel keeps giving A's trajectory
# bit for bit (it broke unnoticed once, outside CI).
option(PLUGFLOW_KERNEL_AB_CHECK "build bench/kernel_ab with this tree's kernel as B and test it (A/A)" OFF)
set(ab_dir "${PLUGFLOW_AB_DIR}")
if(NOT ab_dir AND PLUGFLOW_KERNEL_AB_CHECK)
  set(ab_dir "${PROJECT_SOURCE_DIR}")
endif()
if(ab_dir)
  set(ab_kernel ${ab_dir}/engine/force_loop.cpp)
  add_executable(kernel_ab kernel_ab.cpp ${ab_kernel})
  target_link_libraries(kernel_ab PRIVATE plugflow_io)
  # B compiled as this tree compiles its kernel (engine/CMakeLists.txt's
  # options for force_loop.cpp), plus PLUGFLOW_AB_FLAGS (to measure a flag).
  get_source_file_property(kernel_options ${PROJECT_SOURCE_DIR}/engine/force_loop.cpp
    DIRECTORY ${PROJECT_SOURCE_DIR}/engine COMPILE_OPTIONS)
  if(NOT kernel_options)
    set(kernel_options "")
  endif()
  set(PLUGFLOW_AB_FLAGS "" CACHE STRING "extra compile options for kernel_ab's B kernel (a ;-list)")
  set_source_files_properties(${ab_kernel} PROPERTIES
    COMPILE_DEFINITIONS "compute_forces=compute_forces_b;release_force_buffers=release_force_buffers_b;force_buffer_bytes=force_buffer_bytes_b;records_in_place_from=records_in_place_from_b;set_records_in_place_from=set_records_in_place_from_b;block_times_on=block_times_on_b;block_times_table=block_times_table_b;simd8=simd8_b"
    COMPILE_OPTIONS "${kernel_options};${PLUGFLOW_AB_FLAGS}")
  # B's kernel against B's own headers: only if the types both kernels share
  # (GrainStore, NeighbourList, ForceRequest, EnergyTally) and their inline
  # members are the same in both trees; otherwise the linker keeps one copy
  # of each inline member for both and B runs on the wrong layout.
  option(PLUGFLOW_AB_OWN_HEADERS "compile kernel_ab's B against B's own headers" OFF)
  if(PLUGFLOW_AB_OWN_HEADERS)
    set_source_files_properties(${ab_kernel} PROPERTIES INCLUDE_DIRECTORIES ${ab_dir})
  endif()
endif()
