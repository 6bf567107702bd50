add_subdirectory(common)
add_subdirectory(pmd-lab)
add_subdirectory(pmdctl)
