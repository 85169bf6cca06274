"""Pure-numpy mathematics of SPEC.md: model, control, UKF, references, slip profiles, metrics.

Nothing in this package imports ROS, PyBullet or any I/O library.
"""
