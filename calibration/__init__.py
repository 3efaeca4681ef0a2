"""Hand-eye calibration of the fixed RGB-D camera against the arm (board on the gripper)."""
