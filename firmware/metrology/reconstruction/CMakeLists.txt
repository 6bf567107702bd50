# sources of metrology/reconstruction are added here with target_sources(pmd_metrology PRIVATE ...)
