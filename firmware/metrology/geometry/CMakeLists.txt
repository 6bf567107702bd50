target_sources(pmd_metrology PRIVATE camera.cpp screen.cpp)
