"""``colcon build`` of the package (colcon-core, colcon-ros, ament_package from PyPI) gives the
install tree ``ros2 run`` needs, and the executables resolved through the ament index run.

The build is shared with test_nodes.py (ros_helpers.colcon_install builds once per session).
"""

from __future__ import annotations

import subprocess

import pytest
import ros_helpers as rh


@pytest.fixture(scope="module")
def prefix(tmp_path_factory):
    return rh.colcon_install(tmp_path_factory.mktemp("colcon"))


def test_install_tree(prefix):
    lib = prefix / "lib" / "slip_ukf_ros"
    for name in rh.NODES:
        assert (lib / name).is_file(), name
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / "slip_ukf_ros").is_file()
    assert (prefix / "share" / "slip_ukf_ros" / "package.xml").is_file()
    assert (prefix / "share" / "slip_ukf_ros" / "params" / rh.E2.name).is_file()
    assert any((prefix / "lib").glob("python3*/site-packages/slip_ukf_ros/nodes/plant.py"))


def test_ament_index_resolves_the_install(prefix):
    env = rh.installed_env(prefix)
    for name in rh.NODES:
        assert rh.ros2_run_path("slip_ukf_ros", name, env) == prefix / "lib" / "slip_ukf_ros" / name


@pytest.mark.parametrize("name", rh.NODES)
def test_installed_executable_reads_parameters(prefix, name):
    """Each installed script imports the installed package, reads a ROS 2 parameter file and
    rejects an out-of-range value with exit 2 and one line naming it (start-up and SIGINT are
    covered by test_nodes.py::test_each_node_starts_alone_and_stops_on_sigint)."""
    env = rh.installed_env(prefix)
    exe = rh.ros2_run_path("slip_ukf_ros", name, env)
    code = "import slip_ukf_ros, sys; print(slip_ukf_ros.__file__)"
    where = subprocess.run(
        [str(rh.VENV_BIN / "python"), "-c", code], env=env, capture_output=True, text=True, cwd=prefix
    )
    assert str(prefix) in where.stdout, where.stdout + where.stderr
    run = subprocess.run(
        [str(exe), "--ros-args", "--params-file", str(rh.E2), "-p", "dt:=5.0"],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        cwd=prefix,
    )
    assert run.returncode == 2, run.stdout + run.stderr
    lines = [ln for ln in run.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and f"{name}.dt" in lines[0], run.stderr
