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
# bench/kernel_ab against this tree's own kernel (tools/check builds it:
# PLUGFLOW_KERNEL_AB_CHECK): B, the kernel compiled a second time under
# renamed symbols, must take A's trajectory bit for bit, on 1 and 2
# threads, on the dense cohesive and damped pile (the full kernel path).
# Not when kernel_ab is configured against another tree (PLUGFLOW_AB_DIR):
# then its trajectories may rightly differ.
if(TARGET kernel_ab AND NOT PLUGFLOW_AB_DIR)
  foreach(threads 1 2)
    set(name "bench: kernel_ab A/A on ${threads} thread(s) stays bitwise equal")
    add_test(NAME "${name}" COMMAND kernel_ab ${CMAKE_CURRENT_SOURCE_DIR}/data/restart/dense_pile.toml 60 --warm 5)
    set_tests_properties("${name}" PROPERTIES
      ENVIRONMENT "OMP_NUM_THREADS=${threads};OMP_WAIT_POLICY=PASSIVE"
      PASS_REGULAR_EXPRESSION " [1-9][0-9]* steps each: .*trajectories bitwise equal"
      FAIL_REGULAR_EXPRESSION "differ")
  endforeach()
endif()
