"""Old home of ``slip-ukf-replay`` (a ROS node: it lives at the top, :mod:`slip_ukf_ros.replay`)."""

from slip_ukf_ros.replay import *  # noqa: F401,F403 (this session's re-export for installed scripts)
from slip_ukf_ros.replay import main  # noqa: F401
