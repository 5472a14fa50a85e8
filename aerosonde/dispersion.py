"""The flown plant is not the design model: seeded parameter dispersion and unmodelled gusts.

Shared by the simulator (``ftc-sim --dispersion FRAC``, seeded by ``--seed``) and the offline
evaluator (``ftc-eval robustness``); the service is never told what was drawn.

Linear (``thesis``) airframe, INTERFACES.md "Airframes":

* :func:`disperse_linear` -- every nonzero entry of A and B scaled by its own factor
  ``1 + U(-frac, frac)``, zeros kept (the structure of the model stays; the kinematic ones of
  rows phi and psi are scaled too, as "every nonzero entry" says). A pure function of
  ``(A, B, frac, rng)``; :func:`dispersion_rng` is the one seeded stream both sides draw from
  (independent of the disturbance and sensor-noise streams of the same seed, so a dispersed run
  flies the same noise as its undispersed twin).
* :data:`GUSTS` -- gusts outside span(E) (E = 15 ones(5, 2) spans only the all-ones
  direction): the lateral gust components of the Dryden model (MIL-F-8785C), each band-limited
  white noise held over each telemetry period like the modelled disturbance (variance psd / T
  per period, so its continuous intensity is ``psd`` at every rate). The aerodynamic forces and
  moments see the air-relative motion, so a gust velocity g enters like minus the state it
  adds to, through the aerodynamic rows (v, p, r) of A only (the kinematic rows phi, psi are
  untouched):

  - ``side``: side-velocity gust v_g (m/s), direction -A[(v, p, r), v]: a side force, a
    rolling moment (dihedral) and a yawing moment (weathercock); psd in (m/s)^2 s;
  - ``roll``: rolling gust p_g (rad/s), direction -A[(v, p, r), p]: mostly a rolling moment
    (roll damping L_p); psd in (rad/s)^2 s.

  :func:`gust_matrix` gives the directions as the columns of G (n, g) from the design A; the
  flown plant is ``xdot = A' x + B' delta + E n1 + G n2``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["AERO_ROWS", "DISPERSION_STREAM", "GUST_STREAM", "GUSTS", "Gust", "disperse_linear",
           "dispersion_rng", "gust_rng", "gust_matrix", "PlantVariant", "linear_variants"]

DISPERSION_STREAM = 0xD15      # SeedSequence key of the dispersion draws of a seed
GUST_STREAM = 0x6057           # SeedSequence key of the unmodelled-gust draws of a seed
MAX_FRAC = 1.0                 # exclusive: a factor 1 + U(-frac, frac) stays > 0 (no sign flip)


AERO_ROWS = (0, 1, 2)          # rows of [v, p, r, phi, psi] where forces and moments act


@dataclass(frozen=True)
class Gust:
    """An unmodelled gust: the state (column of A) whose air-relative value it changes."""
    name: str
    state: int
    unit: str


GUSTS = {"side": Gust("side", 0, "m/s (side-velocity gust v_g)"),
         "roll": Gust("roll", 1, "rad/s (rolling gust p_g)")}


def dispersion_rng(seed: int) -> np.random.Generator:
    """The generator the dispersion of run ``seed`` is drawn from (own SeedSequence stream)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), DISPERSION_STREAM]))


def gust_rng(seed: int) -> np.random.Generator:
    """The generator the unmodelled gusts of run ``seed`` are drawn from (own stream)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), GUST_STREAM]))


def disperse_linear(A, B, frac: float, rng: np.random.Generator
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(A', B'): every nonzero entry of A and B times its own ``1 + U(-frac, frac)``.

    Parameters
    ----------
    A, B : (n, n), (n, k) continuous model matrices (any units; the result has the same).
    frac : float in [0, MAX_FRAC); 0 returns copies of A and B (the rng is still advanced by
        the same draws, so a case list stays aligned whatever its fractions).
    rng : the draws, one uniform per entry of A then of B in row-major order (zeros included,
        so the draw for an entry does not depend on which other entries are zero).

    Raises ``ValueError`` for a non-finite or out-of-range ``frac``.
    """
    frac = float(frac)
    if not (np.isfinite(frac) and 0.0 <= frac < MAX_FRAC):
        raise ValueError(f"dispersion fraction must be in [0, {MAX_FRAC:g}), got {frac!r}")
    A = np.array(A, float)
    B = np.array(B, float)
    fa = 1.0 + rng.uniform(-frac, frac, A.shape)
    fb = 1.0 + rng.uniform(-frac, frac, B.shape)
    return np.where(A != 0.0, A * fa, 0.0), np.where(B != 0.0, B * fb, 0.0)


def gust_matrix(A, names) -> np.ndarray:
    """G (n, g): per gust name (``GUSTS``), in the order given, minus the column of A of the
    state it adds to, on the aerodynamic rows only (:data:`AERO_ROWS`)."""
    A = np.asarray(A, float)
    G = np.zeros((A.shape[0], len(names)))
    rows = list(AERO_ROWS)
    for j, name in enumerate(names):
        if name not in GUSTS:
            raise ValueError(f"unknown gust {name!r}; known: {sorted(GUSTS)}")
        G[rows, j] = -A[rows, GUSTS[name].state]
    return G


@dataclass(frozen=True)
class PlantVariant:
    """How a batch of flown plants differs from the design model (one row per run).

    ``A`` (B, n, n) and ``B`` (B, n, 2): each row's dispersed matrices, or None for the design
    model's; ``G`` (n, g) unmodelled gust directions and ``gust_psd`` (g,) their intensities
    (g = 0: none). Built by :func:`linear_variants`.
    """
    A: np.ndarray | None = None
    B: np.ndarray | None = None
    G: np.ndarray | None = None
    gust_psd: np.ndarray | None = None

    @property
    def n_gusts(self) -> int:
        return 0 if self.G is None else self.G.shape[1]


def linear_variants(A, B, rows: int, frac: float, seed: int, gusts: dict | None = None
                    ) -> PlantVariant:
    """``rows`` plants: row i dispersed with :func:`dispersion_rng` (``seed`` + i), plus
    ``gusts`` {name: psd} on every row. ``frac = 0`` and no gusts: the design model."""
    gusts = dict(gusts or {})
    Av = Bv = None
    if frac > 0:
        pairs = [disperse_linear(A, B, frac, dispersion_rng(seed + i)) for i in range(rows)]
        Av = np.stack([p[0] for p in pairs])
        Bv = np.stack([p[1] for p in pairs])
    G = psd = None
    if gusts:
        G = gust_matrix(A, list(gusts))
        psd = np.array([float(v) for v in gusts.values()])
        if not np.all(np.isfinite(psd) & (psd >= 0)):
            raise ValueError(f"gust psd must be finite and >= 0, got {gusts}")
    return PlantVariant(A=Av, B=Bv, G=G, gust_psd=psd)
