pmd_metrology_module(pmd_fringe pattern.cpp decode.cpp edge_extension.cpp)
target_link_libraries(pmd_fringe PUBLIC pmd_core)
# The decode loops are the hot path of every measurement; -O3 lets GCC
# vectorise them (RelWithDebInfo is -O2). No errno and no FP traps let the
# selects and square roots of the per-pixel loops vectorise too; nothing here
# reads errno or FP exception flags.
set_source_files_properties(decode.cpp PROPERTIES COMPILE_OPTIONS "-O3;-fno-math-errno;-fno-trapping-math")
