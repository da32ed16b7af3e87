# analysis: reads what runs wrote (never engine internals). Issue 4 fills it.
file(GLOB PLUGFLOW_ANALYSIS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(plugflow_analysis ${PLUGFLOW_ANALYSIS_SOURCES})
target_include_directories(plugflow_analysis PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(plugflow_analysis PUBLIC plugflow_io Eigen3::Eigen)
