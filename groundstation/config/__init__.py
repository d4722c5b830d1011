"""What the operator writes: mission files and hardware profiles, read into frozen dataclasses.

- :mod:`.mission_file`: reading and writing a mission file
  (:func:`~.mission_file.load_mission`), the shipped missions, plausibility warnings on this
  module's logger;
- :mod:`.mission_schema`: the mission as one frozen dataclass per table, each checked when
  built;
- :mod:`.mission_checks`: the value checks and the faults they collect
  (:class:`~.mission_checks.MissionError`);
- :mod:`.mission_toml`: the TOML text, read with :mod:`tomllib`, and the line of each key;
- :mod:`.toml_tables`: the table machinery mission files and hardware profiles share (unknown,
  misplaced and duplicate keys, ``_deg`` angles, every fault with its line);
- :mod:`.hardware_profile`: a lab's drone link, motion capture and rigid bodies
  (``--hardware PROFILE``), read as a mission file is;
- :mod:`.hardware_options`: the station's options on hardware from a profile and the flags over
  it, each field saying where it came from;
- :mod:`.mocap_axes`: the mocap's up axis and rigid bodies as a profile names them, and Motive's
  Y up turned into the station's z up.
"""
