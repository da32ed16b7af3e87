add_executable(plugflow plugflow_main.cpp)
target_link_libraries(plugflow PRIVATE plugflow_io CLI11::CLI11)
set_target_properties(plugflow PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})

add_executable(plugflow-analyze analyze_main.cpp)
target_link_libraries(plugflow-analyze PRIVATE plugflow_analysis CLI11::CLI11)
set_target_properties(plugflow-analyze PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
