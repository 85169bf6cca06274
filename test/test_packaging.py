"""Packaging: rosdep keys that resolve, every import declared, the licence, the launch file.

- every ``*_depend`` key of package.xml is one that rosdistro defines
  (``test/data/rosdistro_keys.yaml``: the keys we use, each with the file and line of
  github.com/ros/rosdistro where it was found, at the commit named there);
- every third-party module imported by the package (and by the tests and benchmarks) maps to a
  package.xml key and a pip requirement (setup.py, or requirements/*.txt for the ROS 2 wheels);
- LICENSE holds the Apache-2.0 text package.xml and setup.py declare;
- launch/suite.launch.py names only executables, packages and parameter files that exist, is
  installed by ``colcon build``, and runs where ``launch_ros`` imports (a ROS 2 install).
"""

from __future__ import annotations

import ast
import importlib.util
import re
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest
import ros_helpers as rh
import yaml

ROOT = rh.ROOT
LAUNCH_FILE = ROOT / "launch" / "suite.launch.py"
ROS_WHEELS = "requirements/ros.txt"  # the ros-jazzy-* wheels, for machines without /opt/ros/jazzy
#: import name → (rosdep key, pip requirement or where pip users get it). ROS packages: the key
#: is the package name and the wheel is ros-jazzy-<name> (requirements/ros.txt).
IMPORTS: dict[str, tuple[str, str]] = {
    "numpy": ("python3-numpy", "numpy"),
    "scipy": ("python3-scipy", "scipy"),
    "yaml": ("python3-yaml", "pyyaml"),
    "matplotlib": ("python3-matplotlib", "matplotlib"),
    "tqdm": ("python3-tqdm", "tqdm"),
    "numba": ("python3-numba", "numba"),
    "pybullet": ("python3-pybullet-pip", "pybullet"),
    "pybullet_utils": ("python3-pybullet-pip", "pybullet"),
    "pinocchio": ("pinocchio", "pin"),
    "rosbags": ("python3-rosbags-pip", "rosbags"),
    "ruamel": ("python3-ruamel.yaml", "ruamel.yaml"),
    "mcap_ros2": ("mcap-ros2-support", "mcap-ros2-support"),
    # no rosdep key of their own: the mcap-ros2-support key pip-installs mcap, which needs both
    "mcap": ("mcap-ros2-support", "mcap"),
    "zstandard": ("mcap-ros2-support", "zstandard"),
    "lz4": ("mcap-ros2-support", "lz4"),
    "dask": ("", "dask[distributed]"),  # optional (slip-ukf-sweep/-campaign --cluster): the 'cluster' extra
    "pyarrow": ("", "pyarrow"),  # slip-ukf-campaign's Parquet table; no rosdep key
    "mujoco": ("", "mujoco"),  # optional (plant.backend: mujoco): the 'mujoco' extra; no rosdep key
    **{
        name: (name, f"ros-jazzy-{name.replace('_', '-')}")
        for name in (
            "rclpy",
            "std_msgs",
            "std_srvs",
            "nav_msgs",
            "sensor_msgs",
            "geometry_msgs",
            "diagnostic_msgs",
            "rosgraph_msgs",
            "ament_index_python",
        )
    },
    "rcl_interfaces": ("rcl_interfaces", "ros-jazzy-rclpy"),  # a dependency of the rclpy wheel
    "builtin_interfaces": ("builtin_interfaces", "ros-jazzy-rclpy"),
    # ROS 2 installs only (their code is skipped where they do not import): no wheel
    "launch": ("launch", ""),
    "launch_ros": ("launch_ros", ""),
    "tf2_msgs": ("tf2_msgs", ""),
}
TEST_IMPORTS: dict[str, tuple[str, str]] = {
    "pytest": ("python3-pytest", "pytest"),
    "filterpy": ("python3-filterpy-pip", "filterpy"),
}


def package_keys(kinds: tuple[str, ...]) -> set[str]:
    root = ET.parse(ROOT / "package.xml").getroot()
    return {e.text.strip() for e in root if e.tag in kinds}


def setup_keywords() -> dict:
    """The literal keyword arguments of setup.py's ``setup(...)`` call."""
    tree = ast.parse((ROOT / "setup.py").read_text())
    call = next(n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "setup")
    out = {}
    for kw in call.keywords:
        try:
            out[kw.arg] = ast.literal_eval(kw.value)
        except ValueError:
            pass
    return out


def requirement_names(lines: list[str]) -> set[str]:
    names = set()
    for line in lines:
        line = line.split("#", 1)[0].strip()
        if line:
            names.add(re.split(r"[<>=!~;\s]", line, maxsplit=1)[0].lower())
    return names


def pip_requirements(files: tuple[str, ...] = (ROS_WHEELS,)) -> set[str]:
    """Names of setup.py's install_requires and every extra (an optional import is declared in an
    extra), and of the requirement ``files``."""
    kw = setup_keywords()
    lines = list(kw["install_requires"])
    for extra in kw.get("extras_require", {}).values():
        lines += extra
    for name in files:
        lines += (ROOT / name).read_text().splitlines()
    return (
        requirement_names(lines)
        | {re.sub(r"\[.*", "", n) for n in requirement_names(lines)}
        | requirement_names([ln for ln in lines if "[" in ln])
    )


def third_party_imports(*dirs: str) -> dict[str, str]:
    """{top-level module: first file importing it} of every non-stdlib, non-local import."""
    local = {"slip_ukf_ros", "ros_helpers", "faults_peer", "conftest", "run_all"}
    local |= {p.stem for d in dirs for p in (ROOT / d).rglob("*.py")}
    found: dict[str, str] = {}
    for d in dirs:
        for path in sorted((ROOT / d).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                for name in names:
                    top = name.split(".")[0]
                    if top not in sys.stdlib_module_names and top not in local:
                        found.setdefault(top, str(path.relative_to(ROOT)))
    return found


def test_every_rosdep_key_is_in_rosdistro():
    known = yaml.safe_load((ROOT / "test" / "data" / "rosdistro_keys.yaml").read_text())["keys"]
    keys = package_keys(("depend", "exec_depend", "build_depend", "test_depend", "buildtool_depend"))
    assert keys, "package.xml declares no dependency"
    unknown = sorted(keys - set(known))
    assert not unknown, f"package.xml keys that rosdistro does not define: {unknown}"


def test_every_package_import_is_declared():
    exec_keys = package_keys(("depend", "exec_depend"))
    pip = pip_requirements()
    imports = third_party_imports("slip_ukf_ros", "launch")
    assert {"numpy", "rclpy", "rosbags", "mcap"} <= set(imports)  # the scan sees real imports
    undeclared = sorted(f"{m} ({where})" for m, where in imports.items() if m not in IMPORTS)
    assert not undeclared, f"imports missing from this test's table and from the package: {undeclared}"
    for module in imports:
        key, req = IMPORTS[module]
        assert not key or key in exec_keys, f"{module}: rosdep key {key} not an exec_depend of package.xml"
        assert not req or req.lower() in pip, f"{module}: pip requirement {req} not in setup.py / {ROS_WHEELS}"


def test_every_test_import_is_declared():
    keys = package_keys(("depend", "exec_depend", "test_depend"))
    pip = pip_requirements(files=(ROS_WHEELS, "requirements/dev.txt"))
    table = {**IMPORTS, **TEST_IMPORTS}
    imports = third_party_imports("test", "benchmarks")
    assert "pytest" in imports
    for module, where in imports.items():
        assert module in table, f"{module} ({where}) is declared nowhere"
        key, req = table[module]
        assert not key or key in keys, f"{module}: rosdep key {key} not in package.xml"
        assert not req or req.lower() in pip, f"{module}: {req} not in setup.py's extras or requirements/dev.txt"


def test_license_is_the_declared_apache_2():
    text = (ROOT / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text
    assert "END OF TERMS AND CONDITIONS" in text and len(text.splitlines()) > 150  # the full text
    root = ET.parse(ROOT / "package.xml").getroot()
    assert root.find("license").text == "Apache-2.0" == setup_keywords()["license"]


def launch_tree() -> dict[str, object]:
    """Module-level constants of the launch file and the keyword names of its Node(...) calls."""
    tree = ast.parse(LAUNCH_FILE.read_text())
    consts = {
        t.id: ast.literal_eval(n.value)
        for n in tree.body
        if isinstance(n, ast.Assign)
        for t in n.targets
        if isinstance(t, ast.Name)
    }
    nodes = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "Node"]
    consts["node_calls"] = [{kw.arg: ast.unparse(kw.value) for kw in n.keywords} for n in nodes]
    return consts


def test_launch_file_names_only_what_exists():
    from slip_ukf_ros.app import demo, launch

    c = launch_tree()
    assert c["PACKAGE"] == ET.parse(ROOT / "package.xml").getroot().find("name").text
    assert c["NODES"] == launch.NODE_ORDER  # the nodes slip-ukf-launch starts, in its order
    scripts = {e.split("=")[0].strip() for e in setup_keywords().get("entry_points", {}).get("console_scripts", [])}
    if not scripts:  # console_scripts is computed in setup.py: read the NODES tuple it uses
        scripts = set(
            ast.literal_eval(
                next(
                    n.value
                    for n in ast.parse((ROOT / "setup.py").read_text()).body
                    if isinstance(n, ast.Assign) and getattr(n.targets[0], "id", "") == "NODES"
                )
            )
        )
    assert set(c["NODES"]) <= scripts, f"not executables of the package: {set(c['NODES']) - scripts}"
    assert (ROOT / "params" / c["DEFAULT_PARAMS"]).is_file() and c["DEFAULT_PARAMS"] == demo.DEFAULT.name
    assert len(c["node_calls"]) == 1, "one Node(...) call, in the loop over NODES"
    call = c["node_calls"][0]
    assert call["package"] == "PACKAGE" and call["executable"] == "name" and call["name"] == "name"
    assert call["parameters"].startswith("[params"), call


@pytest.fixture(scope="module")
def prefix(tmp_path_factory):
    return rh.colcon_install(tmp_path_factory.mktemp("colcon"))


def test_colcon_installs_launch_file_and_license(prefix):
    share = prefix / "share" / "slip_ukf_ros"
    assert (share / "launch" / "suite.launch.py").read_text() == LAUNCH_FILE.read_text()
    assert (share / "LICENSE").is_file()


@pytest.mark.skipif(
    importlib.util.find_spec("launch_ros") is None,
    reason="launch_ros does not import (no ROS 2 install here; the ros-jazzy-* wheels lack it)",
)
def test_launch_file_runs_the_suite(prefix, tmp_path):
    """``ros2 launch``'s LaunchService on the installed launch file: a short E2 run is recorded."""
    params = yaml.safe_load(rh.E2.read_text())
    params["/**"]["ros__parameters"]["duration"] = 1.0
    (tmp_path / "short.yaml").write_text(yaml.safe_dump(params))
    bag = tmp_path / "bag"
    code = (
        "import sys; from launch import LaunchService; "
        "from launch.launch_description_sources import PythonLaunchDescriptionSource; "
        "from launch.actions import IncludeLaunchDescription; from launch import LaunchDescription; "
        f"ls = LaunchService(); ls.include_launch_description(IncludeLaunchDescription("
        f"PythonLaunchDescriptionSource({str(prefix / 'share/slip_ukf_ros/launch/suite.launch.py')!r}), "
        f"launch_arguments={{'params_file': {str(tmp_path / 'short.yaml')!r}, 'bag': {str(bag)!r}}}.items())); "
        "sys.exit(ls.run())"
    )
    run = subprocess.run(
        [sys.executable, "-c", code],
        env=rh.installed_env(prefix),
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts.get("/slip_ukf/odom", 0) >= 90 and counts.get("/ground_truth/odom", 0) >= 90, counts
