# sources of metrology/fringe are added here with target_sources(pmd_metrology PRIVATE ...)
