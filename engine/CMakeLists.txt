add_library(plugflow_engine
  grain_store.cpp
  huge_page_arena.cpp
  neighbour_list.cpp
  flow_reference.cpp
  contact_history.cpp
  force_loop.cpp
  integrator.cpp
  memory_census.cpp
  simulation.cpp
  scene_builder.cpp
  scene_setup.cpp
  stability.cpp
)
target_include_directories(plugflow_engine PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(plugflow_engine PUBLIC OpenMP::OpenMP_CXX)
