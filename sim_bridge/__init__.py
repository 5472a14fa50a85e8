"""sim_bridge: the bundled SITL-style Aerosonde lateral simulator (``ftc-sim``).

The plants and the surface/fault model are :mod:`aerosonde`'s. Modules: :mod:`.vehicle` (the
vehicle, sans-IO: physics, faults, failsafe, command holding), :mod:`.plants` (the linear and the
JSBSim plant it flies), :mod:`.adapter` (MAVLink <-> vehicle calls, sans-IO), :mod:`.actuators`
(runtime fault records around ``aerosonde.Surfaces``), :mod:`.sensors` (the same for the lateral
sensors, around ``aerosonde.sensors``), :mod:`.mav` (codec), :mod:`.link` (asyncio UDP endpoint),
:mod:`.sim` (the real-time and lockstep drivers), :mod:`.recording` (tlog and truth CSV),
:mod:`.cli` (``ftc-sim``). It never imports ``ftc_service``; the only thing between the two
is MAVLink.
"""
