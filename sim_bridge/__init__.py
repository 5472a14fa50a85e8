"""sim_bridge: the bundled SITL-style Aerosonde lateral simulator (``ftc-sim``).

The plant and the surface/fault model are :mod:`aerosonde`'s. Modules: :mod:`.actuators`
(runtime fault records around ``aerosonde.Surfaces``), :mod:`.mav` (message building, sans-IO), :mod:`.link` (asyncio UDP endpoint), :mod:`.sim` (run
loop, real time and lockstep), :mod:`.recording` (tlog and truth CSV), :mod:`.cli` (``ftc-sim``).
It never imports ``ftc_service``; the only thing between the two is MAVLink.
"""
