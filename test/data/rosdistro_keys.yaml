# rosdep keys slip_ukf_ros declares in package.xml, and where each was found in
# github.com/ros/rosdistro at commit 8468e88ccd523427f9131e39d2af0938f1c298b2 (2026-08-22).
# rosdep/*.yaml: a top-level key at that line; jazzy/distribution.yaml: a package released
# by that repository (rosdep resolves it as ros-jazzy-<name>). Regenerate by hand when a key is added.
rosdistro_commit: 8468e88ccd523427f9131e39d2af0938f1c298b2
keys:
  ament_index_python: "jazzy/distribution.yaml: repository ament_index"
  builtin_interfaces: "jazzy/distribution.yaml: repository rcl_interfaces"
  diagnostic_msgs: "jazzy/distribution.yaml: repository common_interfaces"
  geometry_msgs: "jazzy/distribution.yaml: repository common_interfaces"
  launch: "jazzy/distribution.yaml: repository launch"
  launch_ros: "jazzy/distribution.yaml: repository launch_ros"
  mcap-ros2-support: "rosdep/python.yaml:328"
  nav_msgs: "jazzy/distribution.yaml: repository common_interfaces"
  pinocchio: "jazzy/distribution.yaml: repository pinocchio"
  python3-filterpy-pip: "rosdep/python.yaml:4132"
  python3-matplotlib: "rosdep/python.yaml:5437"
  python3-numba: "rosdep/python.yaml:5920"  # package.xml: exec_depend python3-numba
  python3-numpy: "rosdep/python.yaml:5923"
  python3-pybullet-pip: "rosdep/python.yaml:6691"
  python3-pytest: "rosdep/python.yaml:7446"
  python3-pytest-timeout: "rosdep/python.yaml:7556"
  python3-rosbags-pip: "rosdep/python.yaml:7996"
  python3-ruamel.yaml: "rosdep/python.yaml:8105"
  python3-scipy: "rosdep/python.yaml:8194"
  python3-tqdm: "rosdep/python.yaml:9009"
  python3-yaml: "rosdep/python.yaml:9553"
  rcl_interfaces: "jazzy/distribution.yaml: repository rcl_interfaces"
  rclpy: "jazzy/distribution.yaml: repository rclpy"
  rosgraph_msgs: "jazzy/distribution.yaml: repository rcl_interfaces"
  sensor_msgs: "jazzy/distribution.yaml: repository common_interfaces"
  std_msgs: "jazzy/distribution.yaml: repository common_interfaces"
  std_srvs: "jazzy/distribution.yaml: repository common_interfaces"
  tf2_msgs: "jazzy/distribution.yaml: repository geometry2"
