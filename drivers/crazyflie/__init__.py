"""The Crazyflie link on cflib: :class:`~drivers.crazyflie.link.CrazyflieLink`.

:mod:`.commands` holds the mission-command wire format it shares with the fake drone.
"""
