"""Time integrators.  Each module has ``_init`` (set-up force evaluation) and
``_step`` (one step of size dt) kernels over the state tuples; neither knows
which contact law it calls (the law id is passed through to ``forces``)."""

VERLET, DGEM = 0, 1
METHOD_IDS = {"verlet": VERLET, "dgem": DGEM}

# integrator status codes
OK = 0
OVERFLOW = 10  # the pair list overflowed at a rebuild
