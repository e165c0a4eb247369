"""LIGGGHTS baseline: ``pair_style gran model hooke/stiffness tangential history absolute_damping on``."""
