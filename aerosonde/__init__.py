"""aerosonde: the vehicle model that both the simulator (``sim_bridge``) and the offline
evaluator (``ftc_service.evaluation.scenario``) fly.

* :mod:`aerosonde.plant` -- the lateral-directional plant: exact ZOH sub-steps, closed-form
  telemetry periods, seeded noise streams; batchable.
* :mod:`aerosonde.surfaces` -- the two control surfaces of a batch of vehicles: fault kinds
  (abrupt, incipient, intermittent, stuck, float, loss), mechanical and rate limits. The one
  definition of the fault semantics.
* :mod:`aerosonde.sensors` -- sensor faults of a batch of vehicles (bias, drift, stuck readings
  of beta, p, r, phi, psi): the one definition of what a faulty sensor reports.
* :mod:`aerosonde.vehicle` -- plant + surfaces flying a period with the command held, constant
  rows in one exact step, time-varying rows sub-stepped.
* :mod:`aerosonde.dispersion` -- the flown plant is not the design model: seeded dispersion of
  A and B, unmodelled gusts outside span(E) (``ftc-sim --dispersion``, ``ftc-eval robustness``).

Pure numerics: imports only numpy, scipy and ``config``; never ``sim_bridge`` or
``ftc_service`` (both import it).

The JSBSim airframes (issue 11) are modules of their own, not imported here (importing
``aerosonde`` does not load JSBSim):

* :mod:`aerosonde.airframe` -- ``thesis`` | ``aerosonde`` | ``jsbsim:MODEL`` | ``FILE.toml``, the
  JSBSim loader, coefficient dispersion, rad <-> command maps of the surfaces;
* :mod:`aerosonde.trim` -- level-flight trim on the held aircraft (our own solve);
* :mod:`aerosonde.linearise` -- the lateral trim linearisation and its ``[model]`` TOML;
* :mod:`aerosonde.jsbsim_plant` -- one JSBSim aircraft at 1 kHz with its own longitudinal
  autopilot, turbulence and wind, fed a deflection per sub-step by :mod:`aerosonde.surfaces`.
"""
from .plant import Plant, wrap_pi, wrap_pi_scalar, zoh
from .surfaces import EPS, KIND_CODE, Surfaces, fault_params, pulse_on, substep_times
from .vehicle import Vehicle

__all__ = ["Plant", "zoh", "wrap_pi", "wrap_pi_scalar", "Surfaces", "Vehicle", "EPS",
           "KIND_CODE", "fault_params", "pulse_on", "substep_times"]
