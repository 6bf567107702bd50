# pmd_metrology_module(pmd_reconstruction ...) goes here
