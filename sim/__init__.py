"""MuJoCo / MJX side of gaussgrasp: the simulated time-of-flight camera (``sim.tof``); grasp
execution with torque sensing comes with issue 4. ``sim`` imports ``gaussgrasp``, never the
other way round."""
