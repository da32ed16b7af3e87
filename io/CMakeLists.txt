# io: files in and out (TOML scenes, LAMMPS data, H5MD dumps, XDMF, logs,
# checkpoints). Every .cpp here is one reader or writer.
file(GLOB PLUGFLOW_IO_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(plugflow_io ${PLUGFLOW_IO_SOURCES})
target_include_directories(plugflow_io PUBLIC ${CMAKE_SOURCE_DIR} ${HDF5_INCLUDE_DIRS})
target_link_libraries(plugflow_io PUBLIC plugflow_engine tomlplusplus::tomlplusplus ${PLUGFLOW_HDF5_LIBRARIES}
                      nlohmann_json::nlohmann_json cereal::cereal)
target_compile_definitions(plugflow_io PUBLIC PLUGFLOW_VERSION="${PROJECT_VERSION}")
if(PLUGFLOW_HDF5_STATIC)
  target_link_options(plugflow_io INTERFACE LINKER:--as-needed)  # (see PLUGFLOW_STATIC_HDF5)
endif()
# The build stamp (logs, dumps, checkpoints): the commit, regenerated at every
# build rather than at configure time (cmake/git_stamp.cmake).
set(PLUGFLOW_GIT_HEADER ${CMAKE_BINARY_DIR}/generated/plugflow_git.h)
add_custom_target(plugflow_git_stamp
                  COMMAND ${CMAKE_COMMAND} -DSRC=${CMAKE_SOURCE_DIR} -DOUT=${PLUGFLOW_GIT_HEADER}
                          -P ${CMAKE_SOURCE_DIR}/cmake/git_stamp.cmake
                  BYPRODUCTS ${PLUGFLOW_GIT_HEADER}
                  COMMENT "plugflow build stamp")
add_dependencies(plugflow_io plugflow_git_stamp)
target_include_directories(plugflow_io PRIVATE ${CMAKE_BINARY_DIR}/generated)
