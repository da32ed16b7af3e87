# Writes OUT (a header defining PLUGFLOW_GIT) from the commit of SRC, with
# "+dirty" when engine, io, cli or analysis differ from it. Run at every
# build (io/CMakeLists.txt), so a build stamps the tree it was built from;
# the file is rewritten only when the stamp changes, so nothing recompiles
# otherwise.
execute_process(COMMAND git rev-parse --short HEAD WORKING_DIRECTORY ${SRC}
                OUTPUT_VARIABLE commit OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET RESULT_VARIABLE failed)
if(failed OR NOT commit)
  set(commit "unknown")
else()
  execute_process(COMMAND git diff --quiet HEAD -- engine io cli analysis WORKING_DIRECTORY ${SRC}
                  RESULT_VARIABLE dirty ERROR_QUIET)
  if(dirty)
    set(commit "${commit}+dirty")
  endif()
endif()
set(text "#pragma once\n#define PLUGFLOW_GIT \"${commit}\"\n")
if(EXISTS ${OUT})
  file(READ ${OUT} old)
endif()
if(NOT "${old}" STREQUAL "${text}")
  file(WRITE ${OUT} "${text}")
endif()
