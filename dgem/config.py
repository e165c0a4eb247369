"""Every numerical default of the harness, in one place.

Values marked *paper* are Table 1 / section 4.1 of Kishino, Tomiyama and
Tsuchikura (docs/physics.md); the others are this project's choices, each with
the reason it was made.  Nothing else in the package hard-codes a number that a
user might want to change: builders, validators, solvers and the CLI read them
from here.
"""
from __future__ import annotations

import math

# --------------------------------------------------------------------------
# Material (paper, Table 1 notes and section 4.1)
# --------------------------------------------------------------------------
DENSITY = 1000.0  # kg/m^3
KN = 5.0e4  # N/m, normal spring
KT = 3.5e4  # N/m, tangential spring
CN = 0.5  # N s/m, normal dashpot
CT = 0.35  # N s/m, tangential dashpot
FRICTION_DEG = 15.0  # deg, interparticle friction angle
DT = 1.0e-5  # s, time step

#: contact law of a scene that names none (the registry is contact.LAWS)
DEFAULT_LAW = "kishino"

# --------------------------------------------------------------------------
# Paper cells (docs/physics.md, Table 1)
# --------------------------------------------------------------------------
BOUNDARY_DIAMETER = 0.01  # m
#: Interior composition per model: ((count, diameter m), ...).
#: Model B's composition is illegible in the paper; this is the project's
#: documented assumption (docs/physics.md, Table 1).
PRESETS = {
    "paper-A": {"per_row": 9, "interior": ((15, 0.010), (11, 0.014), (8, 0.006))},
    "paper-B": {
        "per_row": 14,
        "interior": ((48, 0.006), (40, 0.008), (72, 0.010), (47, 0.014)),
    },
}
#: Packing fractions the builder accepts (open at 0).  Above about 0.8 a
#: polydisperse 2D set between bumpy walls approaches jamming and no
#: overlap-free state can be generated reliably.
PACKING_MAX = 0.80
#: Interior initial horizontal velocity = this fraction of the imposed
#: profile gammadot * y (paper 4.1: "sufficiently small compared with the
#: boundary speed").
INITIAL_PROFILE_FRACTION = 0.1
DEFAULT_STRAIN = 20.0  # shear strain of a default paper run
DEFAULT_SAMPLE_STRAIN = 0.05  # shear strain per sample (averaging interval)
DEFAULT_SEED = 1

# Packing generator (soft-disc overlap relaxation, see builders.py)
#: Largest overlap a generated packing may keep, as a fraction of the
#: smallest diameter (the issue's acceptance bound is 1e-3; we aim far lower).
PACK_OVERLAP_TOL = 1.0e-6
PACK_MAX_SWEEPS = 200_000
#: Discs are relaxed with radii inflated by this factor so that the final
#: state keeps a small positive gap instead of exact contact.
PACK_INFLATE = 1.0 + 1.0e-5
#: Growth stages from the initial scale to full size (each relaxed), and the
#: initial scale: lam0 = min(PACK_SCALE0_MAX, PACK_SCALE0 sqrt(0.3 / packing)),
#: small enough that random placement is nearly overlap-free.
PACK_STAGES = 12
PACK_SCALE0 = 0.9
PACK_SCALE0_MAX = 0.5
#: Intermediate stages are relaxed to this overlap (fraction of the smallest
#: diameter times the stage scale); only the last stage is relaxed fully.
PACK_STAGE_TOL = 1.0e-3
#: Over-relaxation of the Jacobi push for a disc with several overlaps (the
#: mean push times this); 1.2 converges fastest in trials at packing 0.7-0.8.
PACK_OVER_RELAX = 1.2

# --------------------------------------------------------------------------
# Two-disc scene
# --------------------------------------------------------------------------
TWO_DISC_GAP_FRACTION = 1.0e-3  # initial normal gap / smaller diameter
#: Safety bound on a two-disc run: this many analytic contact times (for an
#: overdamped contact, overlap decay times) after the expected first
#: contact; the run normally stops at separation.
TWO_DISC_MAX_CONTACT_TIMES = 20.0

# --------------------------------------------------------------------------
# Neighbour search
# --------------------------------------------------------------------------
#: Verlet-list skin as a fraction of the smallest diameter.  0.2 d keeps
#: rebuilds rare (walls move <= ~1e-4 m per step at the paper's rates) while
#: the list stays short.  LIGGGHTS' stale shear history depends on it, so the
#: engine decks use the same value.
SKIN_FRACTION = 0.2
#: Pair capacity per particle allocated up front; the list grows (by
#: NEIGHBOUR_GROWTH) when a rebuild fills more than NEIGHBOUR_FILL of it.
NEIGHBOUR_CAPACITY_PER_PARTICLE = 8
NEIGHBOUR_FILL = 0.75
NEIGHBOUR_GROWTH = 2.0
#: the neighbour build walks fixed chunks of consecutive discs, in parallel
#: where threads are given (numba), and joins them in order: the list does
#: not depend on the thread count.  At most BUILD_CHUNKS chunks, each of at
#: least BUILD_CHUNK_DISCS discs (below that one chunk: no scratch, no join)
BUILD_CHUNKS = 8
BUILD_CHUNK_DISCS = 2048

# --------------------------------------------------------------------------
# Integrators
# --------------------------------------------------------------------------
#: DGEM (paper 2.2): stop the eq. 36-38 iteration when the largest residual
#: component is below tol times the largest particle force scale
#: (|M A| + sum of |contact forces| on that particle).
DGEM_TOL = 1.0e-8
DGEM_MAX_ITER = 100
#: The Newton-Krylov solver (dgem, dgem-hht; docs/dgem-step.md):
#: force evaluations per step; each linear solve's relative residual (inexact
#: Newton: the contact linearisation is itself accurate to about delta / d, so
#: a tighter solve buys nothing) and its matrix-vector products; the GMRES
#: basis size (restart length)
NEWTON_MAX_ITER = 20
NEWTON_ETA = 1.0e-4
#: its smallest: a linear solve's relative residual below round-off cannot be reached (and 1e-100 divided by zero)
NEWTON_ETA_MIN = 1.0e-16
NEWTON_MAX_MATVEC = 60
NEWTON_KRYLOV = 20
#: halvings of a Newton correction that raised the residual's norm (each one
#: evaluation; a contact's status change can raise it legitimately, so few)
NEWTON_BACKTRACKS = 2
#: Round-off floor of the DGEM residual, in units of the inertial terms that
#: eq. 31 cancels (a free disc's residual is that noise and nothing else).
DGEM_ROUNDOFF = 64.0 * 2.220446049250313e-16
#: Stability limits in units of 1/omega_max (docs/physics.md, stability):
#: explicit central difference (velocity Verlet, the engines) w dt < 2; the
#: eq. 38 fixed point (mass-only update) about w dt < sqrt(6).
EXPLICIT_STABILITY = 2.0
DGEM_STABILITY = math.sqrt(6.0)

# --------------------------------------------------------------------------
# Upper bounds of the integers a user sets
# --------------------------------------------------------------------------
#: Any count (iterations, products per solve, fuzz examples): the kernels
#: take counts through float64 and cast them to int64, where 2^63 wrapped
#: to a negative count (one iteration per step, every step unconverged).
MAX_COUNT = 2**31 - 1
#: A packing seed: a TOML integer is a signed 64-bit one.
MAX_SEED = 2**63 - 1
#: Interior discs of a scaled cell (about 1 GB of state and pair list).
MAX_DISCS = 1_000_000
#: Local worker processes.
MAX_WORKERS = 1024
#: pytest-xdist workers of ``dgem test``: one per core, at most this many
#: (each compiles the kernels once when numba's cache is cold, about a
#: core-minute and a half; more than this buys little on the suite's longest module)
TEST_WORKERS = 8
#: Steps of one run (duration / dt).  The paper's longest ladder run, strain
#: 60 at 10/s and dt0/4, is 2.4e6; 1e9 is about a day of a paper cell.
MAX_STEPS = 10**9

# --------------------------------------------------------------------------
# Run guards (instability detection)
# --------------------------------------------------------------------------
#: A contact overlap above this fraction of the smaller radius is a failure.
MAX_OVERLAP_FRACTION = 0.5
#: Kinetic + elastic + dissipated energy above this factor times (initial
#: energy + boundary work done so far) is energy the integrator made: the run
#: is unstable.  (The engines, which report no elastic energy or dissipation,
#: compare kinetic energy alone.)
ENERGY_GROWTH_FACTOR = 2.0
#: The contact network's highest mode (dgem.stiffness): relative tolerance
#: of the Lanczos iteration, and the size (unknowns) below which the dense
#: eigenvalue problem is solved instead.
NETWORK_MODE_TOL = 1e-8
NETWORK_MODE_DENSE_BELOW = 60
#: Disc positions (frames x discs) one replay of an engine run may dump when
#: its per-step overlap check could not decide (docs/engines.md): about 50 MB
#: of dump text.
ENGINE_REPLAY_VALUES = 500_000
#: ... and at most this many separate windows (terms of its dump-step expression)
ENGINE_REPLAY_WINDOWS = 32
#: Checkpoint for resume at least this often (wall seconds); an interrupt
#: (SIGINT, SIGTERM) also writes one, at the step where it arrives.
CHECKPOINT_EVERY_S = 30.0
#: One compiled call advances at most this many particle-steps, so that an
#: interrupt is acted on within a fraction of a second at any size.
ADVANCE_PARTICLE_STEPS = 1_000_000
#: Show a progress bar only for runs that last longer than this (s).
PROGRESS_DELAY_S = 3.0
#: Initial overlaps allowed in an explicit particle list (fraction of the
#: smallest diameter): round-off only.
INITIAL_OVERLAP_TOL = 1.0e-9
#: a scene's name is written into engine decks: at most this many characters
#: of printable ASCII, none of the ones an input script or data file treats
#: specially (comments, continuation, variables, quotes, escapes)
SCENE_NAME_MAX = 200
SCENE_NAME_FORBIDDEN = "#$&\"'\\{}`;"

# --------------------------------------------------------------------------
# Observables
# --------------------------------------------------------------------------
#: Observables a scene may ask for.  "reynolds" costs a pass of its own and
#: "trajectory" (every disc's x, y, vx, vy, omega at each sample, written to
#: trajectory.npz) costs memory; the others are reductions of the force pass
#: and of the energy guard, so leaving them out only blanks their columns.
#: The energy ledger, momentum and overlap columns are always reported.
OBSERVABLES = ("stress", "reynolds", "kinetic", "coordination", "trajectory")
DEFAULT_OBSERVABLES = ("stress", "reynolds", "kinetic", "coordination")

# --------------------------------------------------------------------------
# Comparison and campaign analysis (comparisons/)
# --------------------------------------------------------------------------
#: steady window: samples after this fraction of the run are averaged
STEADY_FROM = 0.5
#: block averaging: contiguous blocks and confidence level of the intervals
BLOCKS = 10
CONFIDENCE = 0.95
#: adaptive run length (run.until_ci): the stop rule is checked from the
#: sample at which the steady window holds this many samples (four per block:
#: shorter windows stop on CIs that understate more, tests/test_analysis.py)
UNTIL_CI_MIN_SAMPLES = 4 * BLOCKS
#: strips across the gap for the packing and velocity profiles
PROFILE_BINS = 8
#: clustering index above which a run counts as clustered (see analysis.py)
CLUSTERED = 1.5
#: unsheared packings (seeds) that set the reference contrast of a cell
REFERENCE_SEEDS = 16
#: highest shear rate used for the Bagnold coefficient a (the paper fits below 10/s)
BAGNOLD_MAX_RATE = 10.0
#: family-wise false-alarm rate of the Bagnold-limit test per (backend, packing)
#: (Bonferroni over the sequential departure tests of one packing)
LIMIT_ALPHA = 0.05
#: equivalence margins of the verdicts (two one-sided tests: the 95% CI must lie inside):
#: the Bagnold exponent 2 +- EXPONENT_MARGIN
EXPONENT_MARGIN = 0.3
#: "independent of the rate": tau_R / tau changes by less than this fraction over the rates run
RATE_INDEPENDENCE_MARGIN = 0.25
#: "equal": two values (Models A and B, a backend and the reference) within this fraction
EQUALITY_MARGIN = 0.25
#: samples between trajectory frames in campaign runs (profiles, Fig. 12)
TRAJECTORY_EVERY = 5
#: the answer table's target: each backend's error at the paper's dt resolved
#: to this 95% half-width, in % of the dt -> 0 limit (the seeds it would take are reported)
TARGET_RESOLUTION = 1.0
#: family-wise false-alarm rate of the stationarity check of a campaign point
#: (drift of tau, tau_R and the clustering index between the steady window's halves)
STATIONARITY_ALPHA = 0.05
#: equal strain windows per run for the rate-invariance check (tau / gammadot^2
#: and the clustering index as functions of strain, compared across rates)
INVARIANCE_WINDOWS = 4
#: the energy verdict (eq. 47): the share of tau_R gammadot in the dissipation rate
#: is 1 (the paper) within this margin; the steady energy balance predicts 0
ENERGY_SHARE_MARGIN = 0.5
#: the dt -> 0 ladder (comparisons.limit, ``dgem limit``): the methods of one
#: contact law it compares, dt levels as multiples of the paper's dt (3 dt0 is
#: the largest inside Verlet's stability estimate on the paper's cells, 3.4e-5 s),
#: and the strain of each run (its second half is the steady window)
LIMIT_METHODS = ("verlet", "dgem")
LIMIT_LEVELS = (0.25, 0.5, 1.0, 2.0, 3.0)
LIMIT_STRAIN = 20.0
#: the pathwise side of it (comparisons.limit.pathwise, ``dgem pathwise``): from
#: one state of the sheared cell both methods run this long (s; about 200 steps
#: at dt0, short of the chaos) at dt0 x each level
PATHWISE_HORIZON = 2e-3
PATHWISE_LEVELS = (0.25, 1 / 16, 1 / 64)
#: ... and the velocity gap (m/s) below which two methods agree to round-off
#: (no disc touched anything in the horizon: measured 1e-11 m/s there, 3e-5 m/s
#: and more wherever a contact was made)
PATHWISE_ROUNDOFF = 1e-8
#: the answer ladder of ``make compare`` (comparisons.campaign): every backend at
#: dt0 x each level (a level above its stability estimate on the cell is fitted
#: only where every seed ran it stable), and per contact law its native Verlet
#: also at the fine level, which anchors the joint fit
ANSWER_LEVELS = (1.0, 2.0, 3.0, 4.0)
ANSWER_FINE = 0.5
#: the explicit error (comparisons.limit.joint_fit): the tolerances on |bias|
#: (fractions of the shared dt -> 0 limit) at which the largest dt is given
BIAS_TOLERANCES = (0.01, 0.03, 0.10)
