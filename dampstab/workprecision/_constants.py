"""The trade-off's constants: defaults, safety factors and the up-front size limits."""

from __future__ import annotations

#: Timed runs per verified candidate (the median wall time is reported; the errors and
#: the counts come from the first run). Timings never choose anything.
DEFAULT_REPEATS: int = 1

#: Most repeats of one run (``repeats`` above it is refused).
MAX_REPEATS: int = 100

#: Largest number of steps of an automatic candidate (the sweep's cost guard).
DEFAULT_MAX_STEPS: int = 16384

#: Largest ``max_steps`` / ``max_reference_steps`` accepted, and the most steps of a
#: candidate given by ``steps`` (refused up front above it).
STEP_COUNT_LIMIT: int = 10**7

#: Most entries ``(steps + 1) × modes × state size`` of one prediction (8 bytes each: 400 MB);
#: a given step needing more is refused, an automatic ladder stops below it with a note.
PREDICTION_SIZE_LIMIT: int = 50_000_000

#: Most multiply-adds ``steps × (k·n)²`` of one whole-system prediction (non-modal damping).
WHOLE_SYSTEM_WORK_LIMIT: float = 2e10

#: Automatic steps stay at or below this fraction of the method's largest stable
#: step: at the limit itself a root sits on the unit circle (and a double root
#: there is defective), so the limit is excluded with a little room.
STABILITY_SAFETY: float = 0.95

#: Accuracy target of the automatic step range when no tolerance is given.
DEFAULT_RANGE_TARGET: float = 1e-6

#: Free coordinates up to which a scene's prediction forms the dense linearization (its
#: modes, or the whole-system amplification matrix for non-modal damping).
SCENE_PREDICTION_DENSE_LIMIT: int = 600

#: The reference run's estimated error must be below this fraction of the
#: tolerance (of DEFAULT_RANGE_TARGET without one) to count as converged.
REFERENCE_FRACTION: float = 0.01

#: Most steps the reference run may take.
DEFAULT_MAX_REFERENCE_STEPS: int = 1 << 18

#: Relative tolerance of the modal (classical) damping test ``‖K̃C̃ − C̃K̃‖ ≤ tol ‖K̃‖‖C̃‖``.
MODAL_RTOL: float = 1e-9

#: Intervals of the fine grid on which the largest exact displacement (the error's
#: denominator) is sampled.
SCALE_SAMPLES: int = 8192

#: Fewest steps of an automatic candidate over the whole duration.
MIN_STEPS: int = 8

#: Automatic linear ranges start where the predicted error drops below this (a 100 %
#: error tells nothing more than "too coarse"), keeping one point above it.
USELESS_ERROR: float = 1.0

#: The next method's candidate is verified beside the recommendation when its model work is
#: at most this multiple of the recommendation's (a costlier runner-up would cost more to
#: run, with its reference, than the whole rest of the sweep; it is listed as not run).
RUNNER_UP_WORK_RATIO: float = 2.0

#: A scene's method is searched only while the work its first prediction and its order
#: extrapolate to is at most this multiple of the least work found so far (methods are
#: searched from the least estimated work up); the others keep that one prediction.
SEARCH_WORK_RATIO: float = 4.0
