"""Moon grid: Goldberg polyhedra, H3 cells on the lunar sphere, local frames and coverage."""
