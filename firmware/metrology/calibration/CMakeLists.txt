# pmd_metrology_module(pmd_calibration ...) goes here
