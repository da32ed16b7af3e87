add_library(plugflow_engine
  grain_store.cpp
  huge_page_arena.cpp
  neighbour_list.cpp
  history_pool.cpp
  flow_reference.cpp
  force_loop.cpp
  grain_records.cpp
  integrator.cpp
  memory_census.cpp
  simulation.cpp
  scene_builder.cpp
  scene_setup.cpp
  stability.cpp
)
target_include_directories(plugflow_engine PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(plugflow_engine PUBLIC plugflow_openmp)
# The force kernel with GCC's instruction scheduling before register
# allocation, register pressure in mind (off by default on x86): its rows
# hold more values than the 32 vector registers, and the schedule decides
# what spills. kernel_ab against the same kernel without: 0.95 to 0.98 per
# step on chute_20000 and the flowing state, 1 and 2 threads, against an
# A/A control of 0.98 to 1.00 (bench/README.md "Force loop"); bitwise the
# same trajectories (scheduling reorders no floating-point operation).
# Its functions start on 64-byte lines, so that where the linker puts them
# (the size of the code before them) does not move their loops across the
# core's fetch and op-cache lines: with a change elsewhere in the engine
# that left the kernel on a 32-byte bound, the same kernel ran 7% slower
# on the small box and 16% on chute_20000 on one thread (session 32).
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  set_source_files_properties(force_loop.cpp PROPERTIES COMPILE_OPTIONS "-fschedule-insns;-fsched-pressure;-falign-functions=64")
endif()
