"""UKF wheel-slip estimation and backstepping torque control for a differential-drive robot (ROS 2 Jazzy).

Layers, one folder each, importing only downwards: ``core`` (mathematics) <- ``base`` (settings,
parameter files, resources) <- ``wire`` (messages and their bytes) <- ``plants`` | ``bag`` <-
``compose`` (parameters -> objects) <- ``analysis`` <- ``nodes`` | ``app`` (processes and commands).
"""

from slip_ukf_ros.base import legacy_paths

__version__ = "0.1.0"

legacy_paths.install()
