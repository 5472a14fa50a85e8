"""Batch closed-loop Monte Carlo runs of the core against a sampled Aerosonde plant (offline).

The evaluator flies the simulator's vehicle: ``aerosonde.Vehicle`` (the plant and the surface /
fault model of ``aerosonde``, the same code ``sim_bridge`` runs as a batch of one), exact ZOH at
``substeps`` sub-steps per sample, surfaces evaluated at every sub-step start, mechanical and
rate limits (docs/DESIGN.md). Rows whose surfaces are constant over a period take one exact
closed-form step; rows with a fault starting inside it, a ramp, a pulse train or a slewing rate
limit are sub-stepped. The disturbance is held per sample with variance psd / T and the sensor
noise is white; both are drawn here from one ``default_rng(seed)`` stream (sensor noise, then
disturbance, each sample). Every row is one run; all rows step together through one
:class:`~ftc_service.core.Core`.

JSBSim airframes (``run_batch(..., flight=Flight(...))``, INTERFACES.md "Airframes"): each row is
its own :class:`aerosonde.jsbsim_plant.JSBSimPlant` (one JSBSim instance per run, trimmed at
the airframe's cruise, its longitudinal autopilot on, turbulence, wind and dispersion as
``flight`` says, seeded per row from ``(seed, row)``), stepped at every physics sub-step
(``substeps`` per sample) with the deflection the surfaces model (``aerosonde.Surfaces``, the
same fault semantics and limits) gives for that sub-step: the simulator's JSBSim vehicle. The
measurement is [beta, p, r, phi, psi] of the aircraft (aero/beta-rad, body rates, Euler angles,
psi from [-pi, pi) at the start, then unwrapped as the service's link does) plus the same sensor
noise, with the heading kinematics the linear model leaves out taken out of psi and a heading
setpoint shifted by the same offset, as the service does (``ftc_service.core.heading``, from the
aircraft's theta and q); the modelled disturbance is not drawn
into the plant (the atmosphere is JSBSim's), its random draws are still made so a row's sensor
noise does not depend on the plant. The state ``x`` the summaries read is [v (air-relative), p,
r, phi, psi]. Runs spread over processes by cutting the rows into chunks (:func:`run_chunked`).

With the linear plant, the compiled core, no monitors and no recording, the periods where the
plant allows it (every surface keeps one static command-to-deflection map and no rate limit
acts: :func:`static_periods`) are flown many at a time in one compiled call, plant and
bookkeeping included (``ftc_service.core.kernel.fly``: ``_ROW_CHUNK`` rows at a time through
the whole stretch, each chunk's state gathered into buffers of its own so it stays in the
caches); the others (a fault starting, a ramp or pulse train, a stuck surface being captured)
period by period as before. Same noise stream, same results (to rounding; any chunk size
gives the same bits).
``plant`` (an :class:`aerosonde.dispersion.PlantVariant`) makes the flown plant differ from the
design model the core is given: each row its own dispersed (A, B), and unmodelled gusts G n2
outside span(E), held per sample with variance psd / T and drawn from their own stream
(``aerosonde.dispersion.gust_rng(seed)``, after the modelled disturbance each sample), so a
case with gusts flies the same sensor noise and modelled disturbance as its twin without.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

import config
from aerosonde import KIND_CODE, Plant, Vehicle, fault_params
from aerosonde.dispersion import PlantVariant, gust_rng
from aerosonde.sensors import SENSOR_KIND_CODE, SensorFaults, sensor_param
from aerosonde.surfaces import NONE, STUCK, TIME_VARYING

from ..core import kernel_status
from ..core.design import Design
from ..core.engine import EVENT_DETECTED, Core
from ..core.heading import HeadingKinematics, SetpointSlew, TurnKinematics

__all__ = ["FaultRows", "Trace", "Flight", "JSBSimVehicles", "run_batch", "run_chunked",
           "merge_traces", "fault_rows", "parse_scenario", "vehicle", "static_periods"]

# periods flown per compiled call at most: K * B rows of noise (7 doubles each) in memory
_CHUNK_ROW_PERIODS = 200_000
_FLY: list = []             # the loaded flight kernel (or None once it failed to load)
# rows flown together through a compiled stretch (kernel.fly). Not a multiple of 16: a chunk's
# fields are (k, rows) blocks, so the per-row code of the step (declared rows, isolation) reads
# one entry per field at a stride of 8 * rows bytes; at 128 rows (1 KiB) those addresses fall
# in 4 of the 64 L1 sets and evict each other, at 136 (17 cache lines) they spread over all 64
# (benchmarks.bench_batch_stages --chunk 128 vs 136: 2820 vs 2557 cycles per row-step in fly,
# the declared rows' stages 199 -> 110, the evidence zeroing 186 -> 81)
_ROW_CHUNK = 136


def _flight_kernel():
    """``core.kernel.fly`` compiled for its one signature (from numba's cache), or None when
    the compiled core is not in use or it does not load (then period by period)."""
    if not _FLY:
        try:
            from ..core import kernel_status
            kernel = kernel_status().kernel
            if kernel is None:
                raise ImportError("numpy reference core")
            kernel.fly.compile(kernel.fly_signature())
            kernel.fly.disable_compile()
            _FLY.append(kernel.fly)
        except Exception:          # no numba or no compiler: period by period
            _FLY.append(None)
    return _FLY[0]


def static_periods(veh: Vehicle, k: int, kmax: int) -> int:
    """How many periods from period k (at most ``kmax``) every surface of every row flies with
    one static command-to-deflection map (the same active faults throughout, none starting
    inside a period, no ramp or pulse train acting, no stuck surface left to capture, no rate
    limit): 0 when period k itself is not one."""
    surf = veh.surfaces
    if surf.rate_on:
        return 0
    on = surf.kind != NONE
    if not on.any():
        return kmax
    N, rate = veh.N, veh.rate_hz
    oe = surf._onset_e[on]
    kind = surf.kind[on]
    frozen = surf.frozen[on]

    def t_sub(j, i):
        return (j * N + np.asarray(i, float)) / (float(rate) * N)       # substep_times
    j_on = np.maximum(np.ceil((oe * rate * N - (N - 1)) / N), 0).astype(np.int64)
    for _ in range(2):          # the first period whose last sub-step the fault is active at
        j_on = np.where(t_sub(j_on, N - 1) < oe, j_on + 1, j_on)
        j_on = np.where((j_on > 0) & (t_sub(j_on - 1, N - 1) >= oe), j_on - 1, j_on)
    inside = oe > t_sub(j_on, 0)
    tv = np.isin(kind, TIME_VARYING)
    capture = (kind == STUCK) & np.isnan(frozen)
    blocked = (tv & (k >= j_on)) | ((capture | inside) & (k == j_on))
    if blocked.any():
        return 0
    later = j_on[j_on > k]
    return int(min(kmax, later.min() - k)) if later.size else int(kmax)


@dataclass(frozen=True)
class Flight:
    """How the rows of a JSBSim batch fly: ``airframe`` (a JSBSim airframe name or file),
    ``turbulence`` (none | light | moderate | severe, MIL-F-8785C Dryden), ``wind_ne_m_s``
    steady wind N, E (m/s), ``dispersion`` FRAC of every aerodynamic coefficient (per row)."""
    airframe: str
    turbulence: str = "none"
    wind_ne_m_s: tuple[float, float] = (0.0, 0.0)
    dispersion: float = 0.0


def _row_seed(seed: int, row: int) -> int:
    """The JSBSim seed (turbulence, dispersion, < 2^31) of row ``row`` of a batch ``seed``."""
    return int(np.random.SeedSequence([int(seed), 0xA1F, int(row)]).generate_state(1)[0]
               % (2 ** 31))


class JSBSimVehicles:
    """B JSBSim aircraft behind one batch of surfaces (module docstring); the interface of
    :class:`aerosonde.Vehicle` that :func:`run_batch` uses (``x``, ``output``, ``advance``)."""

    def __init__(self, flight: Flight, limits, rate_limits, rate_hz: float, substeps: int,
                 faults: FaultRows, seed: int, row0: int = 0) -> None:
        from aerosonde.airframe import FT, resolve
        from aerosonde.jsbsim_plant import JSBSimPlant, PlantOptions
        from aerosonde.surfaces import Surfaces, substep_times
        self._times = substep_times
        af = resolve(flight.airframe)
        self.rate_hz, self.N = float(rate_hz), int(substeps)
        B = faults.actuator.shape[0]
        self.B = B
        popts = PlantOptions.at_sample_rate(self.rate_hz, self.N, turbulence=flight.turbulence,
                                            wind_ne_m_s=flight.wind_ne_m_s,
                                            dispersion=flight.dispersion)
        self.plants = [JSBSimPlant(af, replace(popts, seed=_row_seed(seed, row0 + i)))
                       for i in range(B)]
        self.surfaces = Surfaces(limits, rate_limits, 1.0 / popts.physics_rate_hz, B)
        faults.set_surfaces(self.surfaces)
        self._ft = FT
        self._nodes = []
        for jp in self.plants:
            node = jp.fdm.get_property_manager().get_node
            self._nodes.append([node(n) for n in (
                "velocities/v-aero-fps", "velocities/p-rad_sec", "velocities/r-rad_sec",
                "attitude/phi-rad", "attitude/psi-rad", "aero/beta-rad",
                "velocities/q-rad_sec", "attitude/theta-rad")])
        self._read()

    def _read(self) -> None:
        vals = np.array([[n.get_double_value() for n in ns] for ns in self._nodes]).reshape(
            self.B, 8)
        vals[:, 0] *= self._ft
        psi = (vals[:, 4] + np.pi) % (2.0 * np.pi) - np.pi
        prev = getattr(self, "_psi", None)
        if prev is not None:       # unwrapped, as the service's link does (a turn past 180 deg)
            psi = prev + ((psi - prev + np.pi) % (2.0 * np.pi) - np.pi)
        self._psi = psi
        vals[:, 4] = psi
        self.x = vals[:, :5].copy()
        self._y = vals[:, [5, 1, 2, 3, 4]]
        self.q_theta = vals[:, 6:8].copy()     # (B, 2): pitch rate q rad/s, pitch theta rad

    def output(self) -> np.ndarray:
        """Noise-free [beta, p, r, phi, psi] (B, 5) of the aircraft."""
        return self._y.copy()

    @property
    def crashed(self) -> np.ndarray:
        return np.array([jp.crashed for jp in self.plants])

    def advance(self, k: int, u, d=None) -> np.ndarray:
        """Fly period k with commands u (B, 2) held (``d`` ignored: JSBSim's atmosphere);
        returns the mean deflection (B, 2) over the period's sub-steps."""
        first, rows, seq = self.surfaces.period(self._times(k, self.rate_hz, self.N), u)
        mean = first.copy()
        varying = {int(r): j for j, r in enumerate(rows)}
        N = self.N
        for i, (jp, (a, r)) in enumerate(zip(self.plants, first.tolist(), strict=True)):
            j = varying.get(i)
            if j is None:
                jp.hold(a, r, N)              # the deflection held over the period
            else:
                step = jp.step
                for a, r in seq[:, j].tolist():
                    step(a, r)
                mean[i] = seq[:, j].mean(axis=0)
        self._read()
        return mean

SENSOR_SHOWS_EARLY_S = 1e-6   # FaultRows.shows_after_s: a sensor fault is in its onset's sample


@dataclass(frozen=True)
class FaultRows:
    """The faults of each row: arrays with B rows.

    The first six fields are the row's *first* fault (earliest onset; the one its detection
    delay, false alarms and isolation are counted against), shape (B,): on surface
    ``actuator`` (0 aileron, 1 rudder) of ``kind`` (index into ``config.FAULT_KINDS``), or, when
    ``sensor`` >= 0, on that sensor (``config.SENSORS`` index; ``actuator`` and ``kind`` -1), or
    none (all -1, onset inf).

    The tables hold every fault of the row (simultaneous faults): ``surface_kind`` /
    ``surface_onset_s`` (B, 2) and ``surface_p`` (B, 2, 3) (p1, p2, p3 per surface,
    ``aerosonde.surfaces``), ``sensor_kind`` (``config.SENSOR_FAULT_KINDS`` index, -1 none) /
    ``sensor_onset_s`` / ``sensor_p1`` (B, 5) (``aerosonde.sensors``). Left out, they are the
    first fault alone.
    """
    actuator: np.ndarray        # -1 none (or a sensor fault), 0 aileron, 1 rudder
    kind: np.ndarray            # index into config.FAULT_KINDS, -1 none
    onset_s: np.ndarray
    p1: np.ndarray              # magnitude | rate | amplitude | - | - | factor
    p2: np.ndarray              # period (intermittent)
    p3: np.ndarray              # width (intermittent)
    sensor: np.ndarray | None = None          # (B,) the first fault's sensor, -1 none
    surface_kind: np.ndarray | None = None    # (B, 2)
    surface_onset_s: np.ndarray | None = None
    surface_p: np.ndarray | None = None       # (B, 2, 3)
    sensor_kind: np.ndarray | None = None     # (B, 5)
    sensor_onset_s: np.ndarray | None = None
    sensor_p1: np.ndarray | None = None

    def __post_init__(self) -> None:
        B = self.actuator.shape[0]
        put = object.__setattr__
        if self.sensor is None:
            put(self, "sensor", np.full(B, -1))
        if self.surface_kind is None:
            on = [(self.actuator == j) & (self.kind >= 0) for j in (0, 1)]
            put(self, "surface_kind", np.stack([np.where(o, self.kind, -1) for o in on], 1))
            put(self, "surface_onset_s",
                np.stack([np.where(o, self.onset_s, np.inf) for o in on], 1))
            ps = np.stack([self.p1, self.p2, self.p3], -1)                   # (B, 3)
            put(self, "surface_p", np.stack([np.where(o[:, None], ps, [0.0, 1.0, 0.0])
                                             for o in on], 1))
        if self.sensor_kind is None:
            m = len(config.SENSORS)
            put(self, "sensor_kind", np.full((B, m), -1))
            put(self, "sensor_onset_s", np.full((B, m), np.inf))
            put(self, "sensor_p1", np.zeros((B, m)))

    @property
    def shows_after_s(self) -> np.ndarray:
        """(B,) the time after which a sample can show the row's first fault (detections at
        t <= it are false alarms, later ones count for the delay): a surface fault's onset
        (it first shows in the sample after it: the state must move), just before a sensor
        fault's onset (it is in the reading of the sample at its onset; 1 us before, far below
        any sample period)."""
        return np.where(np.asarray(self.sensor) >= 0, self.onset_s - SENSOR_SHOWS_EARLY_S,
                        self.onset_s)

    @property
    def has_sensor_faults(self) -> bool:
        return bool(np.any(np.asarray(self.sensor_kind) >= 0))

    def rows(self, sl) -> FaultRows:
        """The rows ``sl`` (a slice or an index array) of every field."""
        return FaultRows(**{f.name: getattr(self, f.name)[sl] for f in fields(self)})

    def set_surfaces(self, surfaces) -> None:
        """Put every surface fault of the rows on ``surfaces`` (``aerosonde.Surfaces``)."""
        sp = np.asarray(self.surface_p)
        for j in (0, 1):
            surfaces.set_fault(j, np.asarray(self.surface_kind)[:, j],
                               np.asarray(self.surface_onset_s)[:, j], sp[:, j, 0], sp[:, j, 1],
                               sp[:, j, 2])

    def sensor_faults(self) -> SensorFaults | None:
        """The rows' sensor faults (``aerosonde.sensors``), or None when no row has one."""
        if not self.has_sensor_faults:
            return None
        kind = np.asarray(self.sensor_kind)
        sf = SensorFaults(kind.shape[0], kind.shape[1])
        for i in range(kind.shape[1]):
            sf.set_fault(i, kind[:, i], np.asarray(self.sensor_onset_s)[:, i],
                         np.asarray(self.sensor_p1)[:, i])
        return sf


def parse_scenario(text: str) -> tuple[config.FaultSpec, ...]:
    """The faults of one scenario: fault SPECs joined by ``+`` (e.g.
    ``"aileron:abrupt@1:magnitude=0.1 + rudder:abrupt@2:magnitude=0.1"``); ValueError names
    the bad one."""
    return tuple(config.parse_fault_spec(part.strip()) for part in text.split("+"))


def fault_rows(specs: Sequence[config.FaultSpec | Sequence[config.FaultSpec] | None]
               ) -> FaultRows:
    """FaultRows from one parsed spec, a sequence of specs (simultaneous faults: at most one
    per surface and per sensor, else ValueError) or None per row."""
    B = len(specs)
    m = len(config.SENSORS)
    a = np.full(B, -1)
    k = np.full(B, -1)
    sen = np.full(B, -1)
    t0 = np.full(B, np.inf)
    p1, p2, p3 = np.zeros(B), np.ones(B), np.zeros(B)
    sk, so, sp = np.full((B, 2), -1), np.full((B, 2), np.inf), np.tile([0.0, 1.0, 0.0], (B, 2, 1))
    nk, no, n1 = np.full((B, m), -1), np.full((B, m), np.inf), np.zeros((B, m))
    for i, spec in enumerate(specs):
        if spec is None:
            continue
        row = (spec,) if isinstance(spec, config.FaultSpec) else tuple(spec)
        for s in row:
            if s.is_sensor:
                j = s.sensor_index
                if nk[i, j] >= 0:
                    raise ValueError(f"row {i}: two faults on the {s.sensor} sensor")
                nk[i, j], no[i, j] = SENSOR_KIND_CODE[s.kind], s.onset_s
                n1[i, j] = sensor_param(s.kind, dict(s.params))
            else:
                j = s.actuator_index
                if sk[i, j] >= 0:
                    raise ValueError(f"row {i}: two faults on the {s.actuator}")
                sk[i, j], so[i, j] = KIND_CODE[s.kind], s.onset_s
                sp[i, j] = fault_params(s.kind, dict(s.params))
        if not row:
            continue
        first = min(row, key=lambda s: s.onset_s)      # the earliest; ties: the first given
        t0[i] = first.onset_s
        if first.is_sensor:
            sen[i] = first.sensor_index
        else:
            a[i], k[i] = first.actuator_index, KIND_CODE[first.kind]
            p1[i], p2[i], p3[i] = fault_params(first.kind, dict(first.params))
    return FaultRows(a, k, t0, p1, p2, p3, sen, sk, so, sp, nk, no, n1)


@dataclass
class Trace:
    """Per-sample records (T_steps, B, ...) when ``record`` is on, plus per-row summaries."""
    t: np.ndarray
    first_detection_s: np.ndarray        # (B,) first detection at or after onset, nan if none
    false_alarms: np.ndarray             # (B,) detections before onset
    detections: np.ndarray               # (B,) all detections
    actuator_at_detection: np.ndarray    # (B,) isolation at the end of the detection window
    actuator_at_declaration: np.ndarray  # (B,) surface named by the first detection (-2 none)
    kind_at_declaration: np.ndarray      # (B,) kind index named by the first detection (-1 none)
    kind_final: np.ndarray               # (B,) kind at the end of the first window
    ise_phi: np.ndarray                  # (B,) integral of phi^2 after onset, rad^2 s
    ise_beta: np.ndarray                 # (B,) integral of beta^2 after onset
    saturated_frac: np.ndarray           # (B, 2) fraction of samples with a surface at its limit
    unrecoverable: np.ndarray            # (B,) a fault_unrecoverable was raised
    pulse_flags: list = field(default_factory=list)   # per row: detection times (s)
    rec: dict = field(default_factory=dict)
    # one dict per entry of ``monitors``: first_alarm_s (B,) first alarm after onset (nan if
    # none), alarms_before_onset (B,) alarms at t <= onset, alarms (B,) all alarms
    monitors: list = field(default_factory=list)


def vehicle(design: Design, faults: FaultRows, substeps: int = 10,
            plant: PlantVariant | None = None) -> Vehicle:
    """The noise-free batch of vehicles ``run_batch`` flies (B = rows of ``faults``), at the
    design's sample period with ``substeps`` sub-steps, faults set, at the initial state.
    ``plant``: the flown plant's departure from the design model (rows' A, B; gust columns
    appended to E)."""
    cfg = design.cfg
    A, Bc, C, D, E = cfg.model.arrays()
    if plant is not None:
        A = A if plant.A is None else plant.A
        Bc = Bc if plant.B is None else plant.B
        if plant.G is not None:
            E = np.hstack([E, plant.G])
    flown = Plant(A, Bc, C, D, E, 1.0 / design.model.T_s, substeps, np.zeros(E.shape[1]),
                  np.zeros(C.shape[0]))
    veh = Vehicle(flown, design.model.limit_rad, cfg.actuators.rate_limit_rad_s,
                  faults.actuator.shape[0], cfg.model.initial_state)
    faults.set_surfaces(veh.surfaces)
    return veh


def run_batch(design: Design, faults: FaultRows, duration_s: float, seed: int = 0,
              noise: bool = True, substeps: int = 10, record: bool = False,
              ftc: bool = True, progress=None, monitors=None, flight: Flight | None = None,
              row0: int = 0, stretches: bool = True,
              plant: PlantVariant | None = None,
              setpoints: Sequence[tuple[float, str | None, float]] = ()) -> Trace:
    """Run B closed-loop runs for ``duration_s`` of simulated time.

    ``flight``: fly JSBSim aircraft (module docstring), rows seeded from (``seed``, ``row0`` +
    row index), so a chunk of a batch flies what those rows would fly in the whole batch.
    ``plant``: the linear plants differ from the design model (module docstring; not with
    ``flight``).

    ``ftc=False`` flies the nominal LQG only (no reconfiguration: the bank is held on model 0).
    ``progress(fraction)`` is called now and then on long batches.
    ``monitors``: optional objects with ``update(t, res, y, x) -> alarm (B,) bool``, called at
    every sample after the core step with the sample time t (s), the core's
    :class:`~ftc_service.core.StepResult`, the measurement y (B, m) and the true plant state x
    (B, n) at t (read-only views: do not modify). A True entry is one alarm event of that row;
    ``Trace.monitors`` summarises them per monitor. They observe only (the loop is unchanged).
    ``stretches=False`` flies every period through Python (no compiled stretches; the reference
    the compiled path is tested against).
    ``setpoints``: ``(t_s, mode, value_rad)`` entries, every row tracks ``mode`` ("heading",
    "roll", None = regulate to zero) from the first sample at or after t_s
    (``Core.set_setpoint``); the record then holds ``psi`` and ``tracking_error`` too.
    """
    cfg = design.cfg
    model = design.model
    T = model.T_s
    B = faults.actuator.shape[0]
    C = np.asarray(cfg.model.C, float)
    veh: Vehicle | JSBSimVehicles
    if flight is None:
        veh = vehicle(design, faults, substeps, plant)
    else:
        if plant is not None:
            raise ValueError("plant (a linear PlantVariant) and flight (JSBSim) exclude each other")
        veh = JSBSimVehicles(flight, design.model.limit_rad, cfg.actuators.rate_limit_rad_s,
                             1.0 / T, substeps, faults, seed, row0)
    ne = model.E.shape[1]
    rng = np.random.default_rng(seed)
    std_v = np.asarray(cfg.sensor_noise.std, float) if noise else np.zeros(model.m)
    std_d = np.sqrt(cfg.disturbance.psd / T) if noise else np.zeros(ne)
    ng = 0 if plant is None else plant.n_gusts
    if plant is not None and plant.gust_psd is not None and ng:
        rng_g = gust_rng(seed)
        std_g = np.sqrt(plant.gust_psd / T) if noise else np.zeros(ng)
    lim = model.limit_rad
    core = Core(design, B, reconfigure=ftc)
    steps = int(round(duration_s / T))
    first_det = np.full(B, np.nan)
    fa = np.zeros(B, int)
    ndet = np.zeros(B, int)
    kind_final = np.full(B, -1)
    act_final = np.full(B, -2)
    act_decl = np.full(B, -2)
    kind_decl = np.full(B, -1)
    ise_phi = np.zeros(B)
    ise_beta = np.zeros(B)
    sat = np.zeros((B, 2))
    unrec = np.zeros(B, bool)
    det_times: list[list[float]] = [[] for _ in range(B)]
    window_end = np.full(B, -1)
    rec: dict[str, list] = {k: [] for k in ("phi", "beta", "u", "delta", "residual", "sprt",
                                               "fault", "controller", "innovation", "psi",
                                               "tracking_error")}
    sp_steps = sorted((max(0, int(np.ceil(ts / T - 1e-9))), mode, float(v))
                      for ts, mode, v in setpoints)
    tt = np.arange(steps) * T
    mons = list(monitors or [])
    m_first = [np.full(B, np.nan) for _ in mons]
    m_pre = [np.zeros(B, int) for _ in mons]
    m_all = [np.zeros(B, int) for _ in mons]
    sens = faults.sensor_faults()     # faulty readings: period by period (not in the kernel)
    shows = faults.shows_after_s      # a detection at t > shows is after the first fault
    # the heading kinematics the linear model leaves out, taken out of the measured heading
    # (core/heading.py); the linear vehicles fly the model's psi_dot = a42 r: off there
    hk = HeadingKinematics(B, float(model.A[4, 2]), enabled=isinstance(veh, JSBSimVehicles))
    # ... and the turn kinematics of the v and phi rows, a known input to the predictions
    tk = TurnKinematics(np.asarray(cfg.model.A, float), T, enabled=hk.enabled,
                        inertia_kg_m2=cfg.model.inertia_kg_m2)
    # a new setpoint reaches the tracking law through the prefilter (heading.SetpointSlew)
    slew = SetpointSlew(B, cfg.tracking.heading_slew_rad_s, cfg.tracking.roll_slew_rad_s,
                         cfg.tracking.max_roll_rad)
    rows_1 = np.eye(B, dtype=bool)
    flown_sp: list[Any] = [None, 0.0]     # setpoint flown (mode, rad): a heading shifted by c
    fly = _flight_kernel() if (stretches and flight is None and plant is None and sens is None
                               and core.backend == "numba" and not mons and not record) else None

    def one_period(k: int) -> None:
        nonlocal sat, ndet, fa, ise_phi, ise_beta, unrec
        t = k * T
        x = veh.x
        y = veh.output() + rng.standard_normal((B, model.m)) * std_v
        if sens is not None:
            y = sens.apply(t, y)
        new_sp = False
        for ks, mode, v in sp_steps:
            if ks == k:
                if mode is None:
                    core.set_setpoint(None)
                else:                         # from the measured heading (roll) on
                    slew.start(mode, v, y[:, 4] if mode == "heading" else y[:, 3])
                flown_sp[:] = [mode, v]
                new_sp = True
        moving = slew.active.any()
        ref = slew.update(T)
        c = None
        if hk.enabled:
            qt = veh.q_theta                  # type: ignore[union-attr]  # JSBSim only
            c = hk.update(qt[:, 0], y[:, 2], y[:, 3], qt[:, 1], T)
            y = y.copy()
            y[:, 4] -= c
        if flown_sp[0] is not None and (new_sp or moving or
                                         (c is not None and flown_sp[0] == "heading")):
            off = c if (c is not None and flown_sp[0] == "heading") else np.zeros(B)
            for row in range(B):              # the core holds psi_core = ref - c: psi = ref
                core.set_setpoint(flown_sp[0], float(ref[row]) - float(off[row]), rows_1[row])
        res = core.step(y)
        if tk.enabled:
            qt = veh.q_theta                  # type: ignore[union-attr]  # JSBSim only
            core.shift_prediction(tk.increment(qt[:, 0], y[:, 2], y[:, 3], qt[:, 1], y[:, 1]))
        u = res.u
        for i, mon in enumerate(mons):
            al = np.asarray(mon.update(t, res, y, x), bool).reshape(B)
            if al.any():
                m_all[i] += al
                m_pre[i] += al & (t <= shows)
                newm = al & (t > shows) & np.isnan(m_first[i])
                m_first[i][newm] = t
        det = (res.events & EVENT_DETECTED) > 0
        if det.any():
            ndet += det
            pre = det & (t <= shows)
            fa += pre
            post = det & (t > shows)
            newfirst = post & np.isnan(first_det)
            first_det[newfirst] = t
            act_decl[newfirst] = res.actuator[newfirst]
            kind_decl[newfirst] = res.kind[newfirst]
            window_end[newfirst] = k + design.window * design.window_block
            for j in np.nonzero(post)[0]:
                det_times[j].append(t)
        # isolation and kind of the first episode: the last decision while it was still
        # declared, up to the end of the classification window
        track = (window_end >= k) & res.fault
        kind_final[track] = res.kind[track]
        act_final[track] = res.actuator[track]
        unrec |= (res.events & 8) > 0
        after = t >= faults.onset_s
        ise_phi += np.where(after, x[:, 3] ** 2, 0.0) * T
        ise_beta += np.where(after, (x @ C.T)[:, 0] ** 2, 0.0) * T
        dist = rng.standard_normal((B, ne)) * std_d
        if ng:
            dist = np.hstack([dist, rng_g.standard_normal((B, ng)) * std_g])
        delta = veh.advance(k, u, dist)        # mean deflection over the period's sub-steps
        x = veh.x
        sat += (np.abs(delta) >= lim - 1e-9)
        if record:
            rec["phi"].append(x[:, 3].copy())
            rec["beta"].append(y[:, 0].copy())
            rec["u"].append(u.copy())
            rec["delta"].append(delta)
            rec["residual"].append(res.residual.copy())
            rec["sprt"].append(res.sprt.copy())
            rec["fault"].append(res.fault.copy())
            rec["controller"].append(res.controller.copy())
            rec["innovation"].append(res.innovation.copy())
            rec["psi"].append(x[:, 4].copy())
            rec["tracking_error"].append(res.tracking_error.copy())
        if progress is not None and k % max(1, steps // 20) == 0:
            progress(k / steps)

    lin = veh if isinstance(veh, Vehicle) else None   # the linear batch stretches can fly
    k = 0
    if fly is not None:
        assert lin is not None and core.state.buffers is not None    # fly's condition above
        sf, si, sb, _ = core.state.buffers
        p = lin.plant
        surf = lin.surfaces
        nout = np.array(core._nout, np.int64)
        cap = max(1, min(steps, _CHUNK_ROW_PERIODS // B))
        if progress is not None:
            cap = min(cap, max(1, steps // 20))
        log_rows = np.empty(cap * B, np.int64)   # room for a detection per row and period
        log_t = np.empty(cap * B)
        counts = np.zeros(1, np.int64)
        Bc = min(B, _ROW_CHUNK)
        pic = core._pi.copy()                     # fly rewrites its state offsets per chunk
        kmod = kernel_status().kernel
        assert kmod is not None                   # fly loaded: the compiled core
        cbufs = kmod.chunk_buffers(core.state.buffers[3], core._dims, B, Bc)
        mats = [np.ascontiguousarray(a, float) for a in (p.AdN, p.BdN, p.EdN, p.C, p.D, C)]
        onset = np.ascontiguousarray(faults.onset_s, float)
        wsteps = int(design.window * design.window_block)
        lim_w, std_vw, std_dw = (np.array(a, float) for a in (lim, std_v, std_d))  # writable
    while k < steps:
        K = 0
        if fly is not None and lin is not None:
            # a compiled stretch ends before the next setpoint change (set between periods)
            nxt = min([ks for ks, _, _ in sp_steps if ks > k], default=steps)
            K = static_periods(lin, k, min(steps - k, cap, nxt - k))
            if K and (any(ks == k for ks, _, _ in sp_steps) or slew.active.any()):
                K = 0                          # a setpoint is set, or still slewing
        if K == 0 or fly is None:
            one_period(k)
            k += 1
            continue
        t0 = k * T
        act = surf._onset_e <= t0             # the faults active over the whole stretch
        gain = np.where(act, surf._gain, 1.0)
        bias = np.where(act, surf._bias, 0.0)
        fixed = np.ascontiguousarray(act & surf._fixed)
        hold = np.ascontiguousarray(surf._hold, float)
        x = np.ascontiguousarray(veh.x, float)
        noise_k = rng.standard_normal((K, B * (model.m + ne)))   # the per-period draws, in order
        counts[0] = 0
        done = fly(core._pf, core._pi, sf, si, sb, *mats[:5], gain, bias, fixed, hold,
                   lim_w, x, surf.delta, noise_k, std_vw, std_dw,
                   k, float(T), onset, wsteps, mats[5],
                   first_det, fa, ndet, kind_final, act_final, act_decl, kind_decl, window_end,
                   ise_phi, ise_beta, sat, unrec, log_rows, log_t, counts, pic, *cbufs, Bc,
                   nout)
        veh.x = x
        for i in range(int(counts[0])):
            det_times[int(log_rows[i])].append(float(log_t[i]))
        k += done
        if progress is not None:
            progress(k / steps)
    return Trace(t=tt, first_detection_s=first_det, false_alarms=fa, detections=ndet,
                 actuator_at_detection=act_final, actuator_at_declaration=act_decl,
                 kind_at_declaration=kind_decl,
                 kind_final=kind_final, ise_phi=ise_phi,
                 ise_beta=ise_beta, saturated_frac=sat / max(steps, 1), unrecoverable=unrec,
                 pulse_flags=det_times,
                 rec={k: np.array(v) for k, v in rec.items()} if record else {},
                 monitors=[dict(first_alarm_s=f, alarms_before_onset=p, alarms=a)
                           for f, p, a in zip(m_first, m_pre, m_all, strict=True)])


_ROW_FIELDS = ("first_detection_s", "false_alarms", "detections", "actuator_at_detection",
               "actuator_at_declaration", "kind_at_declaration", "kind_final", "ise_phi",
               "ise_beta", "saturated_frac", "unrecoverable")


def merge_traces(parts: list[Trace]) -> Trace:
    """One Trace of the rows of ``parts`` in order (per-row summaries; no records, monitors)."""
    rows: dict[str, Any] = {f: np.concatenate([getattr(p, f) for p in parts])
                            for f in _ROW_FIELDS}
    return Trace(t=parts[0].t, **rows, pulse_flags=[x for p in parts for x in p.pulse_flags])


def _chunk(cfg, rate_hz: float, faults: FaultRows, duration_s: float, seed: int, row0: int,
           flight: Flight | None, substeps: int) -> Trace:
    from ..core.design import design
    return run_batch(design(cfg, rate_hz), faults, duration_s, seed=seed, substeps=substeps,
                     flight=flight, row0=row0)


def run_chunked(cfg, rate_hz: float, faults: FaultRows, duration_s: float, seed: int,
                flight: Flight | None, executor, chunk_rows: int = 24,
                substeps: int = 10) -> Trace:
    """``run_batch`` over the rows of ``faults`` cut into chunks of ``chunk_rows`` run on
    ``executor`` (:mod:`.executor`: this process, local processes or a Dask cluster), each
    chunk designing at ``rate_hz`` itself and seeded from (``seed``, chunk index) for the
    noise; JSBSim rows from (``seed``, row) as in one batch. Rows merged in order."""
    B = faults.actuator.shape[0]
    args = []
    for c, r0 in enumerate(range(0, B, chunk_rows)):
        sl = slice(r0, min(B, r0 + chunk_rows))
        part = faults.rows(sl)
        cseed = int(np.random.SeedSequence([int(seed), c]).generate_state(1)[0])
        args.append((cfg, rate_hz, part, duration_s, cseed, r0, flight, substeps))
    return merge_traces(executor.map(_chunk, args))
