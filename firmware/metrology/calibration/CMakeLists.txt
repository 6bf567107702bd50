# sources of metrology/calibration are added here with target_sources(pmd_metrology PRIVATE ...)
