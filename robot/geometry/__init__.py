"""Geometry of the robot in a world of boxes: box bounds and separating axes, the path sweep and the full
collision checker (imports ``robot.model`` for kinematics)."""
