"""MuJoCo / MJX side of gaussgrasp: the simulated time-of-flight camera (``sim.tof``) and the arm
and hand models (``sim.models``, the start of issue 4's grasp execution: control, torque sensing
and the retry loop are not built yet). ``sim`` imports ``gaussgrasp``, never the other way round."""
