"""Configuration of aerosonde-ftc: one TOML schema shared by the simulator and the service.

Installed as the package ``config`` (source directory ``config/``). The packaged
``default.toml`` holds every model matrix and tuning parameter; a user file is laid over it and
needs only the keys it changes. Every section is a frozen dataclass; :func:`load` validates types,
shapes, ranges and finiteness and raises :class:`ConfigError` naming the offending key.

Both ``sim_bridge`` and ``ftc_service`` read this schema; neither imports the other.
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .errors import FtcError

__all__ = ["FtcError", "ConfigError", "Config", "load", "load_dict", "default_path",
           "parse_fault_spec", "FaultSpec", "FAULT_KINDS", "FAULT_DEFAULTS", "ACTUATORS",
           "SENSORS", "SENSOR_FAULT_KINDS", "SENSOR_FAULT_DEFAULTS"]

ACTUATORS = ("aileron", "rudder")            # the surfaces, in input order (see config.faults)


class ConfigError(FtcError, ValueError):
    """Bad configuration; the message starts with the dotted key at fault."""


Matrix = tuple[tuple[float, ...], ...]
Vector = tuple[float, ...]


def _check(cond: bool, key: str, msg: str) -> None:
    if not cond:
        raise ConfigError(f"config key {key}: {msg}")


# ----------------------------------------------------------------------------------- sections
@dataclass(frozen=True)
class ModelConfig:
    """Continuous LTI model xdot = A x + B u + E n1, y = C x + D u (thesis eqs. 3.13-3.14)."""
    A: Matrix
    B: Matrix
    C: Matrix
    E: Matrix
    D: Matrix | None = None
    initial_state: Vector = ()
    # body inertias (Jx, Jy, Jz, Jxz) kg m^2 of a JSBSim airframe (Beard & McLain's signs:
    # tensor [[Jx, 0, -Jxz], [0, Jy, 0], [-Jxz, 0, Jz]]); () unknown (the thesis airframe):
    # the inertial coupling of a turn is then not modelled (ftc_service.core.heading)
    inertia_kg_m2: Vector = ()

    @property
    def n(self) -> int:
        return len(self.A)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C, D, E) as float arrays; D defaults to zeros."""
        A, B, C, E = (np.array(m, dtype=float) for m in (self.A, self.B, self.C, self.E))
        D = np.zeros((C.shape[0], B.shape[1])) if self.D is None else np.array(self.D, float)
        return A, B, C, D, E

    def validate(self, key: str) -> None:
        A, B, C, D, E = self.arrays()
        n = A.shape[0]
        _check(A.shape == (n, n), f"{key}.A", f"must be square, got {A.shape}")
        _check(B.shape[0] == n and B.shape[1] == 2, f"{key}.B",
               f"must be {n}x2 (aileron, rudder), got {B.shape}")
        _check(C.shape[1] == n, f"{key}.C", f"must have {n} columns, got {C.shape}")
        _check(E.shape[0] == n, f"{key}.E", f"must have {n} rows, got {E.shape}")
        _check(D.shape == (C.shape[0], B.shape[1]), f"{key}.D", f"must be {C.shape[0]}x2")
        _check(len(self.initial_state) in (0, n), f"{key}.initial_state", f"must have {n} entries")
        J = self.inertia_kg_m2
        _check(len(J) in (0, 4), f"{key}.inertia_kg_m2", "must be [] or [Jx, Jy, Jz, Jxz]")
        if J:
            _check(min(J[:3]) > 0 and J[0] * J[2] > J[3] ** 2, f"{key}.inertia_kg_m2",
                   f"must have Jx, Jy, Jz > 0 and Jx Jz > Jxz^2, got {list(J)}")


@dataclass(frozen=True)
class ActuatorConfig:
    limit_rad: Vector = (0.35, 0.35)
    rate_limit_rad_s: Vector = (0.0, 0.0)

    def validate(self, key: str) -> None:
        _check(len(self.limit_rad) == 2 and all(v > 0 for v in self.limit_rad),
               f"{key}.limit_rad", "must be two positive deflection limits (rad)")
        _check(len(self.rate_limit_rad_s) == 2 and all(v >= 0 for v in self.rate_limit_rad_s),
               f"{key}.rate_limit_rad_s", "must be two non-negative rates (rad/s; 0 = none)")


@dataclass(frozen=True)
class DisturbancePreset:
    psd: Vector


@dataclass(frozen=True)
class DisturbanceConfig:
    """Band-limited white disturbance: held over each period T with variance psd / T.

    ``bandwidth_rad_s`` (one per column of E, or none): the detector's turbulence model when
    ``observer.residual = "kalman"``: column j with bandwidth w_j > 0 is a first-order
    shaping-filter state n1_j' = -w_j n1_j + w_j w (w white of intensity psd_j, i.e. n1_j is
    psd_j low-passed at w_j: a Dryden rotary gust); 0 (or none) = white, as everywhere else.
    ``highpass_rad_s`` (one per column, or none): column j with h_j > 0 (and w_j > 0) is a
    *rate* gust instead, n1_j = (s / (s + h_j)) (w_j / (s + w_j)) w: psd_j in the band
    h_j << omega << w_j, no power at zero frequency (a rotary gust that is the rate of a
    first-order velocity gust, as MIL-F-8785C's q_g and r_g; ``observer.augment_gusts``).
    ``rotary_gusts``: how a JSBSim airframe's design models the roll and yaw gusts
    (``aerosonde.linearise.airframe_config``): "lowpass" (low-passed white noise,
    ``dryden_psd``) or "rate" (rate gusts, ``rate_gusts``); ignored by the linear models.
    """
    preset: str = "default"
    presets: dict[str, DisturbancePreset] = field(default_factory=dict)
    bandwidth_rad_s: Vector = ()
    highpass_rad_s: Vector = ()
    rotary_gusts: str = "lowpass"
    # turbulence scheduling of the Kalman residual (ftc_service.core.schedule): a second
    # predictor designed for the preset ``schedule_preset`` whose SPRT may alarm only while the
    # innovations show calm air (discounted log-likelihood ratio, memory s, hysteresis nats)
    # and the aircraft has flown level (|phi| <= level_bank_rad) for level_hold_s
    schedule: bool = False
    schedule_preset: str = "none"
    schedule_memory_s: float = 10.0
    schedule_bias_nats_s: float = 5.0
    schedule_enter_nats: float = 40.0
    schedule_leave_nats: float = 10.0
    schedule_cap_nats: float = 300.0
    schedule_level_bank_rad: float = 0.05
    schedule_level_hold_s: float = 5.0

    @property
    def psd(self) -> np.ndarray:
        """Continuous-time intensity of n1 (two-sided PSD, unit^2 s) of the chosen preset."""
        return np.array(self.presets[self.preset].psd, dtype=float)

    def validate(self, key: str) -> None:
        _check(self.preset in self.presets, f"{key}.preset",
               f"unknown preset {self.preset!r}; known: {sorted(self.presets)}")
        _check(self.rotary_gusts in ("lowpass", "rate"), f"{key}.rotary_gusts",
               f"{self.rotary_gusts!r}: expected \"lowpass\" or \"rate\"")
        for name, p in self.presets.items():
            _check(all(v >= 0 for v in p.psd), f"{key}.presets.{name}.psd", "must be >= 0")
        if self.schedule:
            _check(self.schedule_preset in self.presets, f"{key}.schedule_preset",
                   f"unknown preset {self.schedule_preset!r}; known: {sorted(self.presets)}")
        _check(0.1 <= self.schedule_memory_s <= 600.0, f"{key}.schedule_memory_s",
               "must be in [0.1, 600] s")
        _check(0.0 <= self.schedule_level_bank_rad <= 1.0, f"{key}.schedule_level_bank_rad",
               "must be in [0, 1] rad")
        _check(0.0 <= self.schedule_level_hold_s <= 600.0, f"{key}.schedule_level_hold_s",
               "must be in [0, 600] s")
        _check(0.0 <= self.schedule_bias_nats_s <= 1e4, f"{key}.schedule_bias_nats_s",
               "must be in [0, 1e4] nats/s")
        _check(0.0 <= self.schedule_leave_nats < self.schedule_enter_nats
               <= self.schedule_cap_nats <= 1e6, f"{key}.schedule_enter_nats",
               "needs 0 <= schedule_leave_nats < schedule_enter_nats <= schedule_cap_nats "
               "<= 1e6 (nats)")


@dataclass(frozen=True)
class SensorNoiseConfig:
    std: Vector = (0.005, 0.005, 0.005, 0.002, 0.002)
    floor: Vector = (1e-5,) * 5

    def validate(self, key: str) -> None:
        _check(all(v >= 0 for v in self.std), f"{key}.std", "must be >= 0")
        _check(all(v > 0 for v in self.floor), f"{key}.floor", "must be > 0")
        _check(len(self.std) == len(self.floor), f"{key}.floor", "must match std in length")

    def design_std(self) -> np.ndarray:
        """Std the detector assumes: max(std, floor) per output."""
        return np.maximum(np.array(self.std, float), np.array(self.floor, float))


@dataclass(frozen=True)
class MavlinkConfig:
    system_id: int = 1
    vehicle_component: int = 1
    service_component: int = 191
    heartbeat_hz: float = 1.0
    # MAVLink 2 signing (package ftc_mavlink): off while signing_key_file is "".
    signing_key_file: str = ""              # 32-byte secret: 64 hex chars or 32 raw bytes, 0600
    signing_link_id: int = 0                # link id in our outgoing signatures, 0..255
    accept_unsigned_heartbeat: bool = False  # with signing on: take an unsigned HEARTBEAT
    signing_timestamp_file: str = ""        # persist signing timestamps here ("" = do not)

    def validate(self, key: str) -> None:
        _check(1 <= self.system_id <= 255, f"{key}.system_id", "must be in 1..255")
        _check(1 <= self.vehicle_component <= 255, f"{key}.vehicle_component",
               "must be in 1..255")
        _check(1 <= self.service_component <= 255, f"{key}.service_component",
               "must be in 1..255")
        _check(self.heartbeat_hz > 0, f"{key}.heartbeat_hz", "must be > 0")
        _check(0 <= self.signing_link_id <= 255, f"{key}.signing_link_id", "must be in 0..255")
        _check(not self.signing_timestamp_file or bool(self.signing_key_file),
               f"{key}.signing_timestamp_file", "needs mavlink.signing_key_file (signing on)")


@dataclass(frozen=True)
class SimConfig:
    rate_hz: float = 100.0
    physics_substeps: int = 10
    command_timeout_s: float = 0.5
    failsafe: str = "neutral"
    allow_fault_injection: bool = True
    lockstep_wait_log_s: float = 2.0
    seed: int = 0
    faults: tuple[str, ...] = ()

    def validate(self, key: str) -> None:
        _check(0 < self.rate_hz <= 10000, f"{key}.rate_hz", "must be in (0, 10000] Hz")
        _check(self.physics_substeps >= 1, f"{key}.physics_substeps", "must be >= 1")
        _check(self.command_timeout_s > 0, f"{key}.command_timeout_s", "must be > 0")
        _check(self.failsafe in ("neutral", "hold"), f"{key}.failsafe",
               "must be 'neutral' or 'hold'")
        for i, spec in enumerate(self.faults):
            try:
                parse_fault_spec(spec)
            except ValueError as exc:
                raise ConfigError(f"config key {key}.faults[{i}]: {exc}") from None


@dataclass(frozen=True)
class ServiceConfig:
    rate_hz: float = 0.0
    link_loss_periods: int = 25
    lockstep_link_loss_s: float = 3.0   # lockstep: wall-clock silence of the vehicle -> lost
    max_predicted_periods: int = 5
    status_hz: float = 10.0
    alert_history: int = 50
    settle_s: float = 0.2         # start-up window after an estimator restart (ftc_service.service)
    switch_interval_us: float = 200.0  # the process's sys.setswitchinterval; 0 = Python's 5 ms

    def validate(self, key: str) -> None:
        _check(self.rate_hz >= 0, f"{key}.rate_hz", "must be >= 0 (0 = from telemetry)")
        _check(self.switch_interval_us == 0 or 1 <= self.switch_interval_us <= 100_000,
               f"{key}.switch_interval_us", "must be 0 (Python's) or in [1, 100000] us")
        _check(self.link_loss_periods >= 2, f"{key}.link_loss_periods", "must be >= 2")
        _check(0 < self.lockstep_link_loss_s <= 3600, f"{key}.lockstep_link_loss_s",
               "must be in (0, 3600] s")
        _check(self.max_predicted_periods >= 0, f"{key}.max_predicted_periods", "must be >= 0")
        _check(self.status_hz > 0, f"{key}.status_hz", "must be > 0")
        _check(self.alert_history >= 1, f"{key}.alert_history", "must be >= 1")
        _check(0 <= self.settle_s <= 5, f"{key}.settle_s", "must be in [0, 5] s")


@dataclass(frozen=True)
class ZenohConfig:
    listen: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    connect: tuple[str, ...] = ()
    key_prefix: str = "ftc"
    # TLS (endpoints tls/HOST:PORT): PEM files; a relative path is taken from the working dir
    tls_certificate: str = ""     # our certificate on tls/ listeners (with tls_private_key)
    tls_private_key: str = ""     # its private key
    tls_root_ca: str = ""         # CA that signed the peer we connect to (monitor, connect)
    # access control of the service's session: "open" (none) or "read_only" (remote sessions
    # may subscribe to and query <key_prefix>/**, never put or delete into it)
    acl: str = "open"
    # Zenoh user-password authentication (usrpwd): every session connecting to the service must
    # log in as one of the users of this file ("user:password" lines; chmod 600); "" = none
    credentials_file: str = ""
    # with acl = "read_only": these users of credentials_file may put <key_prefix>/<id>/setpoint
    commanders: tuple[str, ...] = ()
    # our own login when we connect to a service that authenticates (monitor, demo, --connect)
    user: str = ""
    password_file: str = ""       # the file holding that user's password (one line; chmod 600)

    def validate(self, key: str) -> None:
        _check(not self.commanders or (self.acl == "read_only" and bool(self.credentials_file)),
               f"{key}.commanders", "needs acl = 'read_only' and credentials_file (a commander "
               "is a user the service authenticates)")
        _check(all(bool(c) and ":" not in c for c in self.commanders), f"{key}.commanders",
               "must be user names (no ':')")
        _check(bool(self.user) == bool(self.password_file),
               f"{key}.password_file" if self.user else f"{key}.user",
               "user and password_file go together (both or neither)")
        _check(bool(self.key_prefix) and "*" not in self.key_prefix, f"{key}.key_prefix",
               "must be a non-empty key without wildcards")
        _check(bool(self.tls_certificate) == bool(self.tls_private_key),
               f"{key}.tls_private_key" if self.tls_certificate else f"{key}.tls_certificate",
               "tls_certificate and tls_private_key go together (both or neither)")
        _check(self.acl in ("open", "read_only"), f"{key}.acl",
               f"must be 'open' or 'read_only', got {self.acl!r}")


@dataclass(frozen=True)
class ObserverConfig:
    """``residual``: "left-ea" (thesis ch. 5-6: the residual decoupled from span(E) by left
    eigenstructure assignment, poles ``eigenvalues``) or "kalman" (``core.observer``
    ``kalman_design``: the innovations of the steady-state Kalman predictor of the model
    augmented with the turbulence's shaping filters, ``disturbance.bandwidth_rad_s``; the
    disturbance is modelled, not decoupled; ``eigenvalues`` unused)."""
    eigenvalues: Vector = (-11.5397, -19.4274, -2.0692, -0.9755, -0.4240)
    residual: str = "left-ea"
    # the Kalman residual's start after a (re)seed: "exact" the time-varying predictor from the
    # seed's error covariance until the steady state (``core.observer.kalman_start``),
    # "steady" the steady-state gain from the first sample
    kalman_start: str = "exact"
    kalman_start_gust: float = 1.0     # the gust states' prior at the seed, x stationary (0..1)

    def validate(self, key: str) -> None:
        _check(self.residual in ("left-ea", "kalman"), f"{key}.residual",
               f"must be \"left-ea\" or \"kalman\", got {self.residual!r}")
        _check(self.kalman_start in ("exact", "steady"), f"{key}.kalman_start",
               f"must be \"exact\" or \"steady\", got {self.kalman_start!r}")
        _check(0.0 <= self.kalman_start_gust <= 1.0, f"{key}.kalman_start_gust",
               "must be in [0, 1] (a fraction of the gusts' stationary covariance)")
        _check(all(v < 0 for v in self.eigenvalues), f"{key}.eigenvalues",
               "must all be negative (stable observer, rad/s)")
        _check(len(set(self.eigenvalues)) == len(self.eigenvalues), f"{key}.eigenvalues",
               "must be distinct")


@dataclass(frozen=True)
class SprtConfig:
    alpha: float = 1e-9
    beta: float = 1e-3
    shift_sigma: tuple[float, ...] = (8.0, 2.0, 0.5)
    clear_samples: int = 25
    glr_window_s: float = 1.0
    glr_nats: float = 20.0
    # the Kalman residual only: the innovations' assumed standard deviation per measured channel
    # (a scalar: every channel), in units of the design's; the tests read eta / margin
    innovation_margin: tuple[float, ...] = (1.0,)
    glr_shapes: tuple[str, ...] = ("step", "ramp")
    # the Kalman residual's GLR: nats added to glr_nats per signature (one value: every
    # signature; two: per surface [aileron, rudder]; 2 len(glr_shapes): per shape and surface)
    glr_extra_nats: tuple[float, ...] = (0.0,)
    # the Kalman residual's GLR: time constant (s) of the slow mean taken off its input per
    # measured channel [beta, p, r, phi, psi] (one value: every channel; 0 = none)
    glr_highpass_s: tuple[float, ...] = (0.0,)
    # the Kalman residual's GLR: the shapes (of glr_shapes) whose candidates count only where
    # their signature explains the innovations since the onset better than a constant bias
    # along the signature's steady direction, by glr_bias_nats (nats; () = no such gate)
    glr_bias_shapes: tuple[str, ...] = ()
    glr_bias_nats: float = 0.0

    def validate(self, key: str) -> None:
        _check(self.glr_window_s >= 0, f"{key}.glr_window_s", "must be >= 0 (0 = off)")
        _check(len(set(self.glr_bias_shapes)) == len(self.glr_bias_shapes)
               and all(s in self.glr_shapes for s in self.glr_bias_shapes),
               f"{key}.glr_bias_shapes", "must be distinct shapes among glr_shapes "
               f"{list(self.glr_shapes)} ([] = no gate)")
        _check(math.isfinite(self.glr_bias_nats) and -50.0 <= self.glr_bias_nats <= 50.0,
               f"{key}.glr_bias_nats", "must be in [-50, 50] nats")
        _check(len(self.glr_highpass_s) >= 1
               and all(v == 0.0 or (math.isfinite(v) and 0.0 < v <= 3600.0)
                       for v in self.glr_highpass_s),
               f"{key}.glr_highpass_s", "must be a non-empty list of time constants in "
               "(0, 3600] s, or 0 (none)")
        _check(len(self.innovation_margin) >= 1
               and all(v >= 1.0 and math.isfinite(v) for v in self.innovation_margin),
               f"{key}.innovation_margin", "must be a non-empty list of factors >= 1")
        _check(len(self.glr_shapes) >= 1 and len(set(self.glr_shapes)) == len(self.glr_shapes)
               and all(s in ("step", "ramp") for s in self.glr_shapes),
               f"{key}.glr_shapes", 'must be distinct shapes among "step", "ramp"')
        _check(self.glr_nats > 0, f"{key}.glr_nats", "must be > 0")
        _check(len(self.glr_extra_nats) in (1, 2, 2 * len(self.glr_shapes))
               and all(v >= 0.0 and math.isfinite(v) for v in self.glr_extra_nats),
               f"{key}.glr_extra_nats", "must be 1, 2 (per surface) or 2 len(glr_shapes) (per "
               "shape and surface) values >= 0, nats")
        _check(0 < self.alpha < 0.5, f"{key}.alpha", "must be in (0, 0.5)")
        _check(0 < self.beta < 0.5, f"{key}.beta", "must be in (0, 0.5)")
        _check(len(self.shift_sigma) >= 1 and all(v > 0 for v in self.shift_sigma),
               f"{key}.shift_sigma", "must be a non-empty list of shifts > 0 (sigmas)")
        _check(self.clear_samples >= 1, f"{key}.clear_samples", "must be >= 1")


@dataclass(frozen=True)
class RobustConfig:
    """Robustness of the residual test to plant != model (``ftc_service.core.robust``).

    ``uncertainty``: assumed relative error of every nonzero entry of A and B (fraction, 0..0.9);
    ``bound_gain``: fraction of the worst-case model-error bound the SPRT allows for (0 = off,
    1 = the worst case); ``process_psd``: intensity of unmodelled white process noise on each
    state derivative, (unit/s)^2 s, added to the residual's noise model (0 = none);
    ``adaptive``: with process_psd, run both noise models and test on the likelier one
    (``memory_s``, ``switch_nats``, ``clip_sigma``), else always the process-noise one.
    ``kalman_bound``: the Kalman residual's model-error bound (the JSBSim airframes; the keys
    above are the left-EA residual's): relative error of the aerodynamic entries of A and B
    allowed for, carried through the predictor's error dynamics onto the SPRT and the GLR
    (``robust.make_predictor_params``; 0 = off); ``kalman_bound_glr``: the same for the GLR's
    numerator (``robust.glr_allowance``; 0 = the GLR does not allow for it; needs
    ``kalman_bound`` > 0).
    """
    uncertainty: float = 0.0
    bound_gain: float = 0.0
    bound_gain_b_ratio: Vector = (1.0,)   # B's entries' gain over A's (one, or per input)
    process_psd: Vector = ()
    adaptive: bool = True          # choose between noise models with and without process_psd
    memory_s: float = 1.0          # memory of that choice's log-likelihoods, s
    switch_nats: float = 30.0      # its hysteresis, nats
    clip_sigma: float = 3.0        # largest |innovation| one sample contributes to it, sigmas
    kalman_bound: float = 0.0      # Kalman residual: model-error bound scale (fraction, 0 = off)
    kalman_bound_glr: float = 0.0  # ... and the GLR's allowance (fraction, 0 = off)

    def validate(self, key: str) -> None:
        _check(0.01 <= self.memory_s <= 100.0, f"{key}.memory_s", "must be in [0.01, 100] s")
        _check(0.0 <= self.switch_nats <= 1e4, f"{key}.switch_nats", "must be in [0, 1e4] nats")
        _check(0.5 <= self.clip_sigma <= 100.0, f"{key}.clip_sigma",
               "must be in [0.5, 100] sigmas")
        _check(0.0 <= self.uncertainty <= 0.9, f"{key}.uncertainty",
               "must be in [0, 0.9] (relative error of the model's entries)")
        _check(0.0 <= self.bound_gain <= 10.0, f"{key}.bound_gain", "must be in [0, 10]")
        _check(len(self.bound_gain_b_ratio) in (1, 2)
               and all(0.0 <= v <= 10.0 for v in self.bound_gain_b_ratio),
               f"{key}.bound_gain_b_ratio",
               "must be one value or two [aileron, rudder], each in [0, 10]")
        _check(0.0 <= self.kalman_bound <= 1.0, f"{key}.kalman_bound",
               "must be in [0, 1] (relative error of the aerodynamic entries)")
        _check(0.0 <= self.kalman_bound_glr <= 1.0, f"{key}.kalman_bound_glr",
               "must be in [0, 1] (relative error of the aerodynamic entries)")
        _check(self.kalman_bound_glr == 0.0 or self.kalman_bound > 0.0,
               f"{key}.kalman_bound_glr", "needs robust.kalman_bound > 0")
        _check(all(v >= 0 for v in self.process_psd), f"{key}.process_psd",
               "must be >= 0 ((unit/s)^2 s per state derivative)")


@dataclass(frozen=True)
class IsolationConfig:
    window_s: float = 1.0
    min_samples: int = 3
    ambiguity_nats: float = 3.0
    sensors: bool = False            # name sensor faults (step GLRs, ftc_service.core.isolation)
    sensor_nats: float = 30.0        # a sensor step must beat every surface step by this ...
    sensor_margin: float = 0.0       # ... and by this fraction of its own GLR
    sensor_wait_s: float = 0.4       # the alert waits at most this long for that decision
    # a sensor is named only on evidence no surface fault of any shape can make (the window's
    # increments off span(G), ``isolation.off_surface``: chi-square, p - 2 dof, under any
    # surface fault) beyond 2 x this
    sensor_off_nats: float = 10.0
    # a surface is named at once (no wait) when no bias or drift of any sensor explains the
    # episode window within 2 x this of the surface faults (``isolation.sensor_misfit``)
    surface_nats: float = 10.0
    onset_window_s: float = 0.5      # onset candidates: the samples this far before detection
    # each candidate's step GLR weighs this long after onset, per sensor [beta, p, r, phi, psi]
    # (surfaces: the longest); phi and psi offsets are seen in their jump: what follows decays
    # with the slowest observer poles, where the residual departs most from its noise model
    sensor_window_s: Vector = (0.2, 0.2, 0.2, 0.02, 0.02)
    second_fault: bool = True        # watch the other surface once one is isolated
    # the Kalman residual's watch starts this long after the first surface is isolated (the
    # transient of that surface's onset, which no fixed direction is blind to, is skipped)
    second_settle_s: float = 0.1
    # a reading repeated exactly this many samples in a row is stuck (white measurement noise,
    # ``sensor_noise.std`` > 0, never repeats a value): a pending declaration names that sensor
    # (0: off)
    stuck_repeats: int = 3

    def validate(self, key: str) -> None:
        _check(self.window_s > 0, f"{key}.window_s", "must be > 0 s")
        _check(self.min_samples >= 1, f"{key}.min_samples", "must be >= 1")
        _check(self.ambiguity_nats >= 0, f"{key}.ambiguity_nats", "must be >= 0")
        _check(self.sensor_nats >= 0, f"{key}.sensor_nats", "must be >= 0")
        _check(0 <= self.sensor_margin < 1, f"{key}.sensor_margin", "must be in [0, 1)")
        _check(self.sensor_wait_s >= 0, f"{key}.sensor_wait_s", "must be >= 0 s")
        _check(self.sensor_off_nats >= 0, f"{key}.sensor_off_nats", "must be >= 0")
        _check(self.surface_nats >= 0, f"{key}.surface_nats", "must be >= 0")
        _check(self.stuck_repeats >= 0, f"{key}.stuck_repeats", "must be >= 0 samples")
        _check(self.second_settle_s >= 0, f"{key}.second_settle_s", "must be >= 0 s")
        _check(self.onset_window_s >= 0, f"{key}.onset_window_s", "must be >= 0 s")
        _check(len(self.sensor_window_s) == len(OUTPUT_NAMES)
               and all(v > 0 for v in self.sensor_window_s), f"{key}.sensor_window_s",
               f"must be {len(OUTPUT_NAMES)} values > 0 s (one per output)")


@dataclass(frozen=True)
class LqrConfig:
    state_max: Vector = (2.0, 0.5, 0.5, 0.05, 0.1)
    input_max: Vector = (0.05, 0.05)

    def validate(self, key: str) -> None:
        _check(all(v > 0 for v in self.state_max), f"{key}.state_max", "must be > 0")
        _check(len(self.input_max) == 2 and all(v > 0 for v in self.input_max),
               f"{key}.input_max", "must be two values > 0")


@dataclass(frozen=True)
class TrackingConfig:
    """Reference tracking (``[tracking]``, ``ftc_service.core.lqg`` "Tracking"): heading and roll
    setpoints followed by the bank's LQG laws with integral action."""
    state_max: Vector = (2.0, 0.5, 0.5, 0.5, 0.1)
    integral_time_s: float = 5.0
    heading_error_limit_rad: float = 0.2618
    integral_band_rad: float = 0.0873
    max_roll_rad: float = 0.5236
    refusal_alert_interval_s: float = 1.0
    heading_slew_rad_s: float = 0.2618      # setpoint prefilter rates (core.heading.SetpointSlew)
    roll_slew_rad_s: float = 0.5236
    turn_gust_bank_rad: float = 0.0         # aerosonde.linearise.turn_yaw_gust (0: level design)

    def validate(self, key: str) -> None:
        _check(all(v > 0 for v in self.state_max), f"{key}.state_max", "must be > 0")
        _check(math.isfinite(self.turn_gust_bank_rad)
               and 0 <= self.turn_gust_bank_rad < math.pi / 2, f"{key}.turn_gust_bank_rad",
               "must be in [0, pi/2) rad (0 = the level design)")
        for name in ("heading_slew_rad_s", "roll_slew_rad_s"):
            v = getattr(self, name)
            _check(math.isfinite(v) and 0 <= v <= 100, f"{key}.{name}",
                   "must be in [0, 100] rad/s (0 = no slew)")
        _check(math.isfinite(self.refusal_alert_interval_s)
               and self.refusal_alert_interval_s >= 0, f"{key}.refusal_alert_interval_s",
               "must be >= 0 s")
        _check(self.integral_time_s > 0, f"{key}.integral_time_s", "must be > 0 s")
        _check(self.heading_error_limit_rad > 0, f"{key}.heading_error_limit_rad",
               "must be > 0 rad")
        _check(self.integral_band_rad > 0, f"{key}.integral_band_rad", "must be > 0 rad")
        _check(0 < self.max_roll_rad < math.pi / 2, f"{key}.max_roll_rad",
               "must be in (0, pi/2) rad")


@dataclass(frozen=True)
class KalmanConfig:
    bias_psd: float = 1e-2
    drift_psd: float = 1.0
    pulse_psd: float = 1e2
    sensor_distrust: float = 1e6     # "<sensor>_sensor" models: that reading's variance x this

    def validate(self, key: str) -> None:
        for name in ("bias_psd", "drift_psd", "pulse_psd", "sensor_distrust"):
            _check(getattr(self, name) > 0, f"{key}.{name}", "must be > 0")


# the lateral outputs in measurement order (sensor-fault models "<sensor>_sensor")
OUTPUT_NAMES = ("beta", "p", "r", "phi", "psi")
MODEL_NAMES = ("nominal",) + tuple(f"{a}_{k}" for a in ACTUATORS
                                   for k in ("bias", "drift", "pulse", "stuck")) \
    + ("aileron_rudder_bias",) + tuple(f"{s}_sensor" for s in OUTPUT_NAMES)


@dataclass(frozen=True)
class MmstConfig:
    a: float = 0.1
    b: float = 1.0
    forgetting: float = 5.0
    dwell_s: float = 0.2
    hysteresis: float = 1.0
    bumpless_tau_s: float = 0.02
    authority_horizon_s: float = 0.5
    authority_persist_s: float = 0.1
    models: tuple[str, ...] = MODEL_NAMES

    def validate(self, key: str) -> None:
        _check(self.a >= 0 and self.b > 0 and self.forgetting > 0, key,
               "need a >= 0, b > 0, forgetting > 0 (thesis section 8.3.2)")
        _check(self.dwell_s >= 0 and self.hysteresis >= 0 and self.bumpless_tau_s >= 0
               and self.authority_horizon_s >= 0 and self.authority_persist_s >= 0, key,
               "need dwell_s, hysteresis, bumpless_tau_s, authority_* >= 0")
        _check(bool(self.models) and self.models[0] == "nominal", f"{key}.models",
               "must start with 'nominal'")
        for m in self.models:
            _check(m in MODEL_NAMES, f"{key}.models", f"unknown model {m!r}; known: {MODEL_NAMES}")


@dataclass(frozen=True)
class Config:
    model: ModelConfig
    actuators: ActuatorConfig
    disturbance: DisturbanceConfig
    sensor_noise: SensorNoiseConfig
    mavlink: MavlinkConfig
    sim: SimConfig
    service: ServiceConfig
    zenoh: ZenohConfig
    observer: ObserverConfig
    sprt: SprtConfig
    robust: RobustConfig
    isolation: IsolationConfig
    lqr: LqrConfig
    kalman: KalmanConfig
    mmst: MmstConfig
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    source: str = "<default>"

    def validate(self) -> None:
        for f in dataclasses.fields(self):
            section = getattr(self, f.name)
            if hasattr(section, "validate"):
                section.validate(f.name)
        n = self.model.n
        m = len(self.model.C)
        _check(len(self.sensor_noise.std) == m, "sensor_noise.std", f"must have {m} entries")
        _check(len(self.observer.eigenvalues) == n, "observer.eigenvalues",
               f"must have {n} entries")
        _check(len(self.lqr.state_max) == n, "lqr.state_max", f"must have {n} entries")
        _check(len(self.tracking.state_max) == n, "tracking.state_max",
               f"must have {n} entries")
        _check(len(self.robust.process_psd) in (0, n), "robust.process_psd",
               f"must have {n} entries (one per state) or none")
        for name, p in self.disturbance.presets.items():
            _check(len(p.psd) == len(self.model.E[0]), f"disturbance.presets.{name}.psd",
                   f"must have {len(self.model.E[0])} entries (columns of E)")
        _check(len(self.disturbance.bandwidth_rad_s) in (0, len(self.model.E[0])),
               "disturbance.bandwidth_rad_s",
               f"must have {len(self.model.E[0])} entries (columns of E) or none")
        hp, bw = self.disturbance.highpass_rad_s, self.disturbance.bandwidth_rad_s
        _check(len(hp) in (0, len(self.model.E[0])), "disturbance.highpass_rad_s",
               f"must have {len(self.model.E[0])} entries (columns of E) or none")
        _check(all(v >= 0 for v in hp), "disturbance.highpass_rad_s", "must be >= 0")
        _check(all(h <= 0 or (len(bw) == len(hp) and bw[j] > 0) for j, h in enumerate(hp)),
               "disturbance.highpass_rad_s",
               "a column with a high-pass corner needs its bandwidth_rad_s > 0")

    def replace(self, **sections: Any) -> Config:
        """A copy with some sections replaced, e.g. ``cfg.replace(sim=...)``; re-validated."""
        new = dataclasses.replace(self, **sections)
        new.validate()
        return new


# ------------------------------------------------------------------------------- conversion
def _convert(value: Any, tp: Any, key: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (types.UnionType, typing.Union):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _convert(value, inner[0], key)
    if tp is float:
        _check(isinstance(value, (int, float)) and not isinstance(value, bool), key,
               f"expected a number, got {value!r}")
        _check(math.isfinite(value), key, f"must be finite, got {value!r}")
        return float(value)
    if tp is int:
        _check(isinstance(value, int) and not isinstance(value, bool), key,
               f"expected an integer, got {value!r}")
        return value
    if tp is bool:
        _check(isinstance(value, bool), key, f"expected true or false, got {value!r}")
        return value
    if tp is str:
        _check(isinstance(value, str), key, f"expected a string, got {value!r}")
        return value
    if origin is tuple:
        _check(isinstance(value, list), key, f"expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        raise TypeError(tp)
    if origin is dict:
        _check(isinstance(value, dict), key, f"expected a table, got {value!r}")
        return {k: _convert(v, args[1], f"{key}.{k}") for k, v in value.items()}
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        _check(isinstance(value, dict), key, f"expected a table, got {value!r}")
        hints = typing.get_type_hints(tp)
        names = {f.name for f in dataclasses.fields(tp)}
        for k in value:
            _check(k in names, f"{key}.{k}" if key else k, "unknown key")
        kwargs = {}
        for f in dataclasses.fields(tp):
            sub = f"{key}.{f.name}" if key else f.name
            if f.name in value:
                kwargs[f.name] = _convert(value[f.name], hints[f.name], sub)
            elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"config key {sub}: missing")
        return tp(**kwargs)
    raise TypeError(f"unsupported schema type {tp!r}")


def _merge(base: dict, over: dict, key: str = "") -> dict:
    out = dict(base)
    for k, v in over.items():
        sub = f"{key}.{k}" if key else k
        if isinstance(v, dict) and isinstance(base.get(k), dict) and not sub.startswith(
                "disturbance.presets."):
            out[k] = _merge(base[k], v, sub)
        else:
            out[k] = v
    return out


def default_path() -> Path:
    """Path of the packaged default configuration."""
    return Path(str(resources.files("config").joinpath("default.toml")))


def _read(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"config file {path}: not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path}: not valid TOML: {exc}") from None


def load_dict(data: dict, source: str = "<dict>", base: dict | None = None) -> Config:
    """Build a validated :class:`Config` from a TOML-shaped dict laid over ``base`` (defaults)."""
    merged = _merge(_read(default_path()) if base is None else base, data)
    merged.pop("source", None)
    cfg = _convert(merged, Config, "")
    cfg = dataclasses.replace(cfg, source=source)
    cfg.validate()
    return cfg


def load(path: str | Path | None = None, overrides: dict | None = None) -> Config:
    """Load the packaged defaults, lay the file at ``path`` (if any) and ``overrides`` over them.

    Raises :class:`ConfigError` with a one-line message naming the bad key.
    """
    data: dict = {}
    source = "<default>"
    if path is not None:
        data = _read(Path(path))
        source = str(path)
    if overrides:
        data = _merge(data, overrides)
    return load_dict(data, source=source)


# The fault grammar lives in config/faults.py; re-exported here for callers of config.*.
from .faults import (  # noqa: E402
    ACTUATORS,
    FAULT_DEFAULTS,
    FAULT_KINDS,
    SENSOR_FAULT_DEFAULTS,
    SENSOR_FAULT_KINDS,
    SENSORS,
    FaultSpec,
    parse_fault_spec,
)
