# Curvature, sphere fit, bow/warp, maps, Stoney stress and the reference
# sphere's verdict (calibration step 5). Pure computation.
pmd_metrology_module(pmd_analysis
  curvature.cpp maps.cpp sphere.cpp bow_warp.cpp stoney.cpp report.cpp verification.cpp nonlocal.cpp)
target_link_libraries(pmd_analysis PUBLIC pmd_core)
# The curvature fit's window sums run along rows of nodes and vectorise at
# -O3 (RelWithDebInfo is -O2); without contraction they round as before.
set_source_files_properties(curvature.cpp PROPERTIES COMPILE_OPTIONS "-O3;-ffp-contract=off")
