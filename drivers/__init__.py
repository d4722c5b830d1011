"""Talking to hardware: wire formats, the Crazyflie and MAVLink links, the NatNet client.

Never imports ``groundstation`` (see DESIGN.md).
"""
