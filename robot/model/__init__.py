"""The robot itself: the PR2 model loaded from its URDF, forward kinematics and arm IK (imports only
``robot.errors``)."""
