# Benchmarks: programs that print a table; scripts beside them run them.
add_executable(checkpoint_speed checkpoint_speed.cpp)
target_link_libraries(checkpoint_speed PRIVATE plugflow_io)
add_executable(make_synthetic_dump make_synthetic_dump.cpp)
target_link_libraries(make_synthetic_dump PRIVATE plugflow_io)
add_executable(head_on head_on.cpp)
target_link_libraries(head_on PRIVATE plugflow_engine)
add_executable(machine_peak machine_peak.cpp)
target_compile_options(machine_peak PRIVATE -Wno-uninitialized)  # GCC 12 header false positive in _mm512_reduce_add_pd
