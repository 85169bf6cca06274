"""The node suite for ROS 2 installs: ``ros2 launch slip_ukf_ros suite.launch.py``.

Starts the same five nodes as ``slip-ukf-launch`` (recorder, estimator, controller, trajectory,
plant; plant last) with one ROS 2 parameter file, the same file ``slip-ukf-launch`` takes (default
``share/slip_ukf_ros/params/e9_creep_incline_circle.yaml``, the ``make demo`` experiment).
The plant waits until every other node reported ready, steps the run, and the nodes leave when
it is recorded; the launch ends when the recorder has closed the bag.

Arguments:
  ``params_file:=PATH``  the experiment (ROS 2 parameter file, sections by node name)
  ``bag:=DIR``           the recorder's bag directory (must not exist; default
                         ``rosbag2_<date>-<time>`` in the working directory)

Unlike ``slip-ukf-launch`` this file picks no ``ROS_DOMAIN_ID`` and writes no ``metrics.json``
(run ``slip-ukf-analyze DIR`` on the bag); export ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and
a ``ROS_DOMAIN_ID`` of your own first.
"""

from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription

PACKAGE = "slip_ukf_ros"
NODES = ("recorder", "estimator", "controller", "trajectory", "plant")  # slip_ukf_ros.app.launch.NODE_ORDER
DEFAULT_PARAMS = "e9_creep_incline_circle.yaml"  # slip_ukf_ros.app.demo.DEFAULT


def _suite(context: object) -> list:
    """The five nodes with the resolved arguments, and the shutdown once the recorder exited."""
    params = LaunchConfiguration("params_file").perform(context)
    bag = LaunchConfiguration("bag").perform(context)
    nodes = []
    for name in NODES:
        extra = [{"out": bag}] if name == "recorder" and bag else []  # (empty: the recorder's default)
        nodes.append(Node(package=PACKAGE, executable=name, name=name, output="screen", parameters=[params, *extra]))
    shutdown = OnProcessExit(target_action=nodes[0], on_exit=[EmitEvent(event=Shutdown(reason="bag closed"))])
    return [*nodes, RegisterEventHandler(shutdown)]


def generate_launch_description() -> LaunchDescription:
    """Declare the two arguments; the nodes are made once they are known (:func:`_suite`)."""
    share = get_package_share_directory(PACKAGE)
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "params_file",
                default_value=os.path.join(share, "params", DEFAULT_PARAMS),
                description="ROS 2 parameter file of the experiment",
            ),
            DeclareLaunchArgument(
                "bag",
                default_value="",
                description="recorder bag directory (must not exist; empty: rosbag2_<date>-<time>)",
            ),
            OpaqueFunction(function=_suite),
        ]
    )
