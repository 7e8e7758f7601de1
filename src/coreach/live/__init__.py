"""Live operation across process boundaries: the robot wire protocol, UDP transports, motion
capture streams (NatNet and a plain pose stream), the virtual cell server and the live runner.

Nothing here imports MuJoCo except :mod:`coreach.live.virtual_cell`.
"""
