"""Wire formats, pure functions of bytes shared by the real drivers and the fakes.

- :mod:`.spline`: quantized uniform B-splines, the curve type of the bundle;
- :mod:`.bundle`: the mission bundle (reference, gains, masses, times; CRC-checked);
- :mod:`.gains`: compression of sampled gain schedules and references, and its error;
- :mod:`.chunking`: chunked, acknowledged, verified transfer over CRTP or MAVLink TUNNEL,
  its packets and the receiver; :mod:`.chunk_sender`, its sending side;
- :mod:`.crtp_pose`: the drone's and the rod's mocap poses sent to a Crazyflie;
- :mod:`.start`: the drone's answer to START over either link;
- :mod:`.natnet` (with :mod:`.natnet_base`, :mod:`.natnet_models`): OptiTrack NatNet messages.
"""
