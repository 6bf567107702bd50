# dataset and map I/O: pmd_dataset
