# sources of metrology/integration are added here with target_sources(pmd_metrology PRIVATE ...)
