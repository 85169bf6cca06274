"""slip_ukf_ros: UKF wheel-slip estimation and backstepping control for a differential drive."""

__version__ = "0.1.0"
