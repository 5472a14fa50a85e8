"""Offline evaluation through the same core the service flies (``ftc-eval``).

* :mod:`.scenario` -- fly B runs of the vehicle model closed through
  :class:`~ftc_service.core.Core`;
* :mod:`.evaluate` -- ``ftc-eval thesis`` (the thesis's section 10.4 scenarios) and the CLI;
* :mod:`.campaign` -- ``ftc-eval campaign``: fault grid x seeds x rates, false alarms per hour;
* :mod:`.baselines` -- the detectors we compare against (thesis SPRT, fixed threshold, CUSUM,
  PX4-style attitude check).
"""
