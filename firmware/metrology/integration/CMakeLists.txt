pmd_metrology_module(pmd_integration integrate.cpp stencils.cpp triangular.cpp)
target_link_libraries(pmd_integration PUBLIC pmd_core pmd_cholmod)
# The triangular solves' loops vectorise at -O3 (RelWithDebInfo is -O2);
# without contraction every instruction set rounds them alike
# (triangular.hpp).
set_source_files_properties(triangular.cpp PROPERTIES COMPILE_OPTIONS "-O3;-ffp-contract=off")
