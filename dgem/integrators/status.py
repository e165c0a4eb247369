"""Status codes an integrator's compiled step returns (0 is success)."""

OK = 0
OVERFLOW = 10  # the pair list overflowed at a rebuild
