"""The mission: its state machine, the safety monitor beside it, and what the station needs
around them.

- :mod:`.state_machine`: :class:`MissionMachine`, events in, actions out, every transition
  with its reason; :mod:`.events` its vocabulary (events, actions, :class:`Phase`,
  transitions); :mod:`.plan_flow` its plan side (requests, uploads, starts, switches, new
  attempts) and :mod:`.tail_flow` the replans' tails; :mod:`.timing` its clocks and
  tolerances (:class:`MissionTiming`);
- :mod:`.commands`: what the station does when the machine asks, each command a coroutine;
- :mod:`.watch`: the station's watch over the flying plan (grasp, miss, drift, landing,
  guidance's shifts), with :mod:`.miss` (the cup against the loop at the planned grasp);
- :mod:`.guidance`: terminal guidance, the reference shift in the last second;
- :mod:`.release`: setting the payload down at the target and backing the hook out;
- :mod:`.safety`: :class:`SafetyMonitor`, mocap loss, link loss, tracking error, geofence;
- :mod:`.news`: the terrain-news datagrams of the simulated world;
- :mod:`.ugv_shadow`: the UGV's path controller run beside the real one, for the steering
  the twin starts from;
- :mod:`.options`: everything one run of the station is told (:class:`StationOptions`);
- :mod:`.report`: the mission summary (:class:`MissionSummary`);
- :mod:`.logbook`: the station's records in the MCAP flight log.
"""
