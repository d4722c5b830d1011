"""The hardware, faked honestly: MuJoCo world, fake drone firmware, radio and NatNet server.

Imported only by tests and by the command line's ``--sim`` launcher, which runs it as a
separate process.
"""
