# pmd_metrology_module(pmd_integration ...) goes here
