"""LAMMPS baseline: ``pair_style granular`` hooke / linear_history / damping velocity."""
