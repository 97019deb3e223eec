"""Analysis of the paper's sections 1, 5 and 6: flywheel factor, stationary motions,
stabilizability region, camera errors."""
