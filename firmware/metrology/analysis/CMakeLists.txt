# pmd_metrology_module(pmd_analysis ...) goes here
