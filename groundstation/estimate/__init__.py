"""State estimation from the motion capture (:mod:`.tracks`): the station's trackers of the
drone, the rod, the UGV's bodies and the payload, and what the planner's twin and the drone's
plan start from. Pure functions, read by the mission (:mod:`groundstation.mission`) and the
planning pipeline (:mod:`groundstation.pipeline`) alike."""
