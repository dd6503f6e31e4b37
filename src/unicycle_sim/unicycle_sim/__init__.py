"""Unicycle robot kinematics (eq. (1) of the paper) and its simulator."""
