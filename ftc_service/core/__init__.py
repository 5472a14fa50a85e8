"""The numerical core: pure, batch-shaped maths (arrays in, arrays out; no sockets, no clocks).

One topic per module, in the order of the block diagram:

* :mod:`.model` -- the lateral model and its exact sampling at the loop rate (:mod:`.lti`: ZOH
  and the discrete LQR);
* :mod:`.observer` -- Luenberger observer, residuals decoupled by left eigenstructure assignment;
* :mod:`.whitening` -- innovations filter making each residual channel white, unit variance;
* :mod:`.sprt` -- Wald's two-sided SPRT on every channel;
* :mod:`.robust` -- the model-error bound and the unmodelled-process-noise model of the test;
* :mod:`.isolation` -- which surface, which kind;
* :mod:`.lqg`, :mod:`.mmst` -- the bank of discrete LQG regulators and the switching logic;
* :mod:`.design` -- all of the above designed once per (configuration, rate);
* :mod:`.engine` -- :class:`Core`, one step of everything for B rows (the service uses B = 1,
  the evaluator one row per run), the numpy reference of the step;
* :mod:`.state` -- :class:`~.state.CoreState`, the typed state the step carries;
* :mod:`.heading` -- the heading kinematics the linear model leaves out, a measurement
  transform in front of the core;
* :mod:`.kernel` -- the same step compiled (numba), chosen by :mod:`.backend` (``FTC_KERNEL``,
  fallback to the reference).

``from ftc_service.core import Core, StepResult, KINDS, EVENT_DETECTED`` is the public entry.
"""
from .engine import (
    EVENT_CLEARED,
    EVENT_DETECTED,
    EVENT_SWITCHED,
    EVENT_UNRECOVERABLE,
    KINDS,
    Core,
    StepResult,
    event_names,
    kernel_status,
)

__all__ = ["Core", "StepResult", "KINDS", "EVENT_DETECTED", "EVENT_CLEARED", "EVENT_SWITCHED",
           "EVENT_UNRECOVERABLE", "event_names", "kernel_status"]
