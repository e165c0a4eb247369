"""Status codes an integrator's compiled step returns (0 is success)."""

OK = 0
OVERFLOW = 10  # the pair list overflowed at a rebuild
NO_SOLVER_ARRAYS = 14  # an implicit solver was handed scratch without its arrays (make_work's implicit, krylov)
