# io: files in and out (TOML scenes, LAMMPS data, H5MD dumps, XDMF, logs,
# checkpoints). Every .cpp here is one reader or writer.
file(GLOB PLUGFLOW_IO_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_library(plugflow_io ${PLUGFLOW_IO_SOURCES})
target_include_directories(plugflow_io PUBLIC ${CMAKE_SOURCE_DIR} ${HDF5_INCLUDE_DIRS})
target_link_libraries(plugflow_io PUBLIC plugflow_engine tomlplusplus::tomlplusplus ${HDF5_C_LIBRARIES}
                      nlohmann_json::nlohmann_json cereal::cereal)
target_compile_definitions(plugflow_io PUBLIC PLUGFLOW_GIT="${PLUGFLOW_GIT}"
                           PLUGFLOW_VERSION="${PROJECT_VERSION}")
