"""Offline evaluation through the same core the service flies (``ftc-eval``).

* :mod:`.scenario` -- fly B runs of the vehicle model closed through
  :class:`~ftc_service.core.Core`;
* :mod:`.evaluate` -- ``ftc-eval thesis`` (the thesis's section 10.4 scenarios) and the CLI;
* :mod:`.campaign` -- ``ftc-eval campaign``: fault grid x seeds x rates, false alarms per hour;
  :mod:`.compound` its rows of sensor and simultaneous faults;
* :mod:`.robustness` -- ``ftc-eval robustness``: the detector on plants that are not its model;
  :mod:`.bound` the full-information detection-delay bound;
* :mod:`.baselines` -- the detectors we compare against (thesis SPRT, fixed threshold, CUSUM,
  PX4-style attitude check);
* :mod:`.executor` -- where the chunks run (this process, local workers, a Dask cluster);
  :mod:`.cli_common` the flags and output campaign and robustness share.
"""
