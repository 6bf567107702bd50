# Warnings on our own code only; third-party headers come in as SYSTEM
# includes through their imported targets. -Werror is an option: on by
# default when pmd is the top-level project (and set by every preset), off
# when pmd is built inside another project or by a packager with another
# compiler, where a new compiler's new warning must not break the build.
option(PMD_WARNINGS_AS_ERRORS "Treat compiler warnings in pmd's own code as errors" ${PROJECT_IS_TOP_LEVEL})

function(pmd_warnings target)
  target_compile_options(${target} PRIVATE
    -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion
    -Wnon-virtual-dtor -Wold-style-cast -Woverloaded-virtual)
  if(PMD_WARNINGS_AS_ERRORS)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()
