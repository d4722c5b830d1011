"""The mission: its state machine, the safety monitor beside it, and what the station needs
around them.

- :mod:`.state_machine` (with :mod:`.events`): :class:`MissionMachine`, events in, actions
  out, every transition with its reason;
- :mod:`.safety`: :class:`SafetyMonitor`, mocap loss, link loss, tracking error, geofence;
- :mod:`.news`: the terrain-news datagrams of the simulated world;
- :mod:`.report`: the station's options and the mission summary;
- :mod:`.logbook`: the station's records in the MCAP flight log.
"""
