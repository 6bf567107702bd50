# optical forward model: pmd_sim
