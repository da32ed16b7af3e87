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
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  set_source_files_properties(force_loop.cpp PROPERTIES COMPILE_OPTIONS "-fschedule-insns;-fsched-pressure")
endif()
