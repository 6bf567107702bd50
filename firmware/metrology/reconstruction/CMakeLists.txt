# RC (and, for comparison, OC) reconstruction: decoded screen coordinates ->
# slopes -> heights on the recipe's world grid.
pmd_metrology_module(pmd_reconstruction sampling.cpp rc.cpp rc_kernels.cpp oc.cpp uncertainty.cpp)
target_link_libraries(pmd_reconstruction PUBLIC pmd_core pmd_integration)
# The RC step's arithmetic vectorises across nodes at -O3, with square
# roots that set no errno and selects that may evaluate both sides (no
# trapping math); without contraction every instruction set rounds it
# alike (rc_kernels.hpp).
set_source_files_properties(rc_kernels.cpp sampling.cpp PROPERTIES COMPILE_OPTIONS "-O3;-fno-math-errno;-fno-trapping-math;-ffp-contract=off")
