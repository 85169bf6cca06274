"""ament_python package setup. Dependencies that ROS 2 provides on a ROS machine (rclpy, message
packages) are NOT listed here: on a machine without ROS they come from requirements/ros.txt."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "slip_ukf_ros"
NODES = ("plant", "estimator", "controller", "trajectory", "recorder")
COMMANDS = {
    "slip-ukf-sim": "slip_ukf_ros.app.sim:main",
    "slip-ukf-launch": "slip_ukf_ros.app.launch:main",
    "slip-ukf-analyze": "slip_ukf_ros.analysis.analyze:main",
    "slip-ukf-replay": "slip_ukf_ros.app.replay:main",
    "slip-ukf-reestimate": "slip_ukf_ros.analysis.reestimate:main",
    "slip-ukf-sweep": "slip_ukf_ros.app.sweep:main",
    "slip-ukf-tune": "slip_ukf_ros.analysis.tune_cli:main",
    "slip-ukf-campaign": "slip_ukf_ros.app.campaign.cli:main",
}

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "benchmarks"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml", "LICENSE"]),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/params", glob("params/*.yaml")),
        (f"share/{PACKAGE}/urdf", glob("urdf/*.urdf")),
    ],
    python_requires=">=3.10",
    install_requires=[
        "numpy>=1.24",
        "numba>=0.60",  # compiled hot paths (core/jit); pins numpy below its next major tested
        "scipy>=1.10",
        "pyyaml>=6",
        "pybullet>=3.2.5",
        "pin>=2.7",
        "rosbags>=0.10.11",
        "mcap>=1.1",
        "mcap-ros2-support>=0.5",
        "zstandard",
        "lz4",
        "ruamel.yaml",
        "matplotlib>=3.7",
        "tqdm>=4.60",
        "pyarrow>=14",  # slip-ukf-campaign's Parquet table
    ],
    extras_require={
        "test": ["pytest", "pytest-timeout", "filterpy"],
        "cluster": ["dask[distributed]>=2024.1"],
        "mujoco": ["mujoco==4.2.0"],  # plant.backend: mujoco (imported by plants/mujoco*.py only)
    },
    zip_safe=True,
    maintainer="slip_ukf_ros developers",
    maintainer_email="slip-ukf-ros@example.org",
    description="UKF wheel-slip estimation and backstepping control for a differential-drive robot (ROS 2 Jazzy)",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [f"{name} = {PACKAGE}.nodes.{name}:main" for name in NODES]
        + [f"{cmd} = {target}" for cmd, target in COMMANDS.items()],
    },
)
