"""PR2 pick-and-place safety stack: robot model, kinematics, worlds, collision checking, plan tester."""
