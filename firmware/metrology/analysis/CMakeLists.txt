# sources of metrology/analysis are added here with target_sources(pmd_metrology PRIVATE ...)
