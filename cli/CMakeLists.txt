add_library(plugflow_cli run_loop.cpp commands.cpp scene_checks.cpp signals.cpp steady_watch.cpp export_command.cpp)
target_include_directories(plugflow_cli PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(plugflow_cli PUBLIC plugflow_io plugflow_analysis)

add_executable(plugflow plugflow_main.cpp)
target_link_libraries(plugflow PRIVATE plugflow_cli CLI11::CLI11)
set_target_properties(plugflow PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})

# One file per analysis subcommand.
file(GLOB PLUGFLOW_ANALYZE_COMMANDS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/analyze/*.cpp)
add_executable(plugflow-analyze analyze_main.cpp ${PLUGFLOW_ANALYZE_COMMANDS})
target_include_directories(plugflow-analyze PRIVATE ${CMAKE_SOURCE_DIR})
target_link_libraries(plugflow-analyze PRIVATE plugflow_analysis CLI11::CLI11 nlohmann_json::nlohmann_json)
set_target_properties(plugflow-analyze PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
