"""``groundstation bench WHAT``: figures and ratios against a reference measured in the same run.

One module per benchmark:

- :mod:`~groundstation.bench.plan`: cold SQP, warm replan, one real-time iteration and IPOPT
  on the same transcription of a mission;
- :mod:`~groundstation.bench.twin`: the twin's forecast, its real-time factor and its error
  against the world at 1 ms;
- :mod:`~groundstation.bench.station`: mocap frame in → drone and rod poses out in the
  station, at 360 Hz against ``python -m sim_bridge``;
- :mod:`~groundstation.bench.uplink`: a real plan's bundle up through the radio model, over
  the Crazyflie link and MAVLink ``TUNNEL``;
- :mod:`~groundstation.bench.replan`: the reaction loop stage by stage (predict, plan, lqr,
  encode, upload) over a series of replans, and terminal guidance's shift at the same points;
- :mod:`~groundstation.bench.firmware`: the onboard core's 500 Hz tick on a plan's bundle, in
  C, through its binding and in the Python law, with its flops and the STM32F405's budget;
- :mod:`~groundstation.bench.report`: what they share, the spreads, the table and the JSON
  they print.

``bench campaign`` lives with the campaigns, in :mod:`groundstation.campaign.bench`.
"""
