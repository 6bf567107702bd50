pmd_metrology_module(pmd_fringe pattern.cpp decode.cpp decode_kernels.cpp edge_extension.cpp)
target_link_libraries(pmd_fringe PUBLIC pmd_core)
# The decode loops are the hot path of every measurement; -O3 lets GCC
# vectorise them (RelWithDebInfo is -O2). No errno and no FP traps let the
# selects and square roots of the per-pixel loops vectorise too; nothing here
# reads errno or FP exception flags. No contraction into fused multiply-adds
# (AVX-512 and ARM have them, the x86-64 baseline and AVX2 as we build them
# do not): every instruction set then rounds alike and a decode gives the
# same bits on every controller (decode_kernels.hpp).
set_source_files_properties(decode.cpp decode_kernels.cpp PROPERTIES COMPILE_OPTIONS "-O3;-fno-math-errno;-fno-trapping-math;-ffp-contract=off")
