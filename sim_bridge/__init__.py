"""sim_bridge: the bundled SITL-style Aerosonde lateral simulator (``ftc-sim``).

Modules: :mod:`.plant` (exact ZOH plant, pure), :mod:`.actuators` (limits, faults, pure),
:mod:`.mav` (pymavlink codec, sans-IO), :mod:`.link` (asyncio UDP endpoint), :mod:`.sim` (run
loop, real time and lockstep), :mod:`.recording` (tlog and truth CSV), :mod:`.cli` (``ftc-sim``).
It never imports ``ftc_service``; the only thing between the two is MAVLink.
"""
