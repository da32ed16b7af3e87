find_package(doctest REQUIRED)
include(doctest)
file(GLOB PLUGFLOW_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
add_executable(plugflow_tests ${PLUGFLOW_TEST_SOURCES})
target_link_libraries(plugflow_tests PRIVATE plugflow_io plugflow_analysis doctest::doctest)
target_compile_definitions(plugflow_tests PRIVATE
  PLUGFLOW_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data"
  PLUGFLOW_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
  PLUGFLOW_BINARY="$<TARGET_FILE:plugflow>"
  PLUGFLOW_ANALYZE_BINARY="$<TARGET_FILE:plugflow-analyze>")
add_dependencies(plugflow_tests plugflow plugflow-analyze)
# Passive waiting: ctest runs tests side by side, and spinning OpenMP
# threads of one would starve the other.
doctest_discover_tests(plugflow_tests PROPERTIES ENVIRONMENT "OMP_WAIT_POLICY=PASSIVE")
add_test(NAME "slurm: job script runs, resumes and requeues (stub sbatch/scontrol)"
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/slurm/test_sbatch.sh ${CMAKE_SOURCE_DIR}/tools/slurm/plugflow.sbatch)
