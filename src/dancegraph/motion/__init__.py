"""Motion data: skeletons, motions, quaternions, kinematics, and the file readers."""
