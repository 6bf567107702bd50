# Curvature, sphere fit, bow/warp, maps and Stoney stress. Pure computation.
pmd_metrology_module(pmd_analysis
  curvature.cpp maps.cpp sphere.cpp bow_warp.cpp stoney.cpp report.cpp)
target_link_libraries(pmd_analysis PUBLIC pmd_core)
