"""The package's layering, read from the source (ast), and its room sizes.

Every module lives in a folder named by its layer; the package root holds only ``__init__``.
Every ``import`` of the package is read, module level and inside functions alike, and mapped to
the layer of the folder it names. A module may import a lower layer, or its own group; never a
higher layer nor a sibling group of the same layer. The layers (README "Layout" draws them):

    6  app       nodes/ (one rclpy node per part), app/ (the commands, launcher, campaigns)
    5  analysis  analysis/   (offline: reports, re-estimation, tuning)
    4  compose   compose/    (parameters -> core/plants objects; the model tracker)
    3  plants    plants/     bag  bag/   (physics | MCAP readers and writers)
    2  wire      wire/       (the topic table, message builders, CDR bytes)
    1  base      base/, the package __init__   (settings schema, parameter files, resources)
    0  core      core/       (numpy/numba mathematics)

A cycle among modules (function-level and ``if TYPE_CHECKING:`` imports included) also fails,
naming the circle; so does one between a sub-package taken whole (``core/jit``) and the modules
around it (a kernel module importing a filter that imports another kernel module). No module uses
a private name (``_y``) of another module of the package, and neither do the tests and the
benchmarks: they call the public API (their own helpers' privates are theirs). Then the house
rules on size: no module over 500 lines and no function over 80
(decorators and docstring included). Finally the process test: a trajectory / estimator /
controller node process does not import pybullet, and the offline analysis does not import rclpy.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

PKG = "slip_ukf_ros"
ROOT = Path(__file__).resolve().parents[1] / PKG
#: Folders beside the package whose files use it as a client does (the public API only).
CLIENTS = ("test", "benchmarks")
MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 80

#: top-level folder -> (group, layer). A folder not listed here is not a layer and fails.
FOLDERS: dict[str, tuple[str, int]] = {
    "core": ("core", 0),
    "base": ("base", 1),
    "wire": ("wire", 2),
    "plants": ("plants", 3),
    "bag": ("bag", 3),
    "compose": ("compose", 4),
    "analysis": ("analysis", 5),
    "nodes": ("app", 6),
    "app": ("app", 6),
}


def module_name(path: Path, root: Path = ROOT) -> str:
    """Dotted name of a source file under ``root`` (``bag/reader.py`` -> ``slip_ukf_ros.bag.reader``)."""
    parts = path.relative_to(root.parent).with_suffix("").parts
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def all_modules(root: Path = ROOT) -> dict[str, Path]:
    """Every module of the package tree at ``root``, by dotted name."""
    return {module_name(p, root): p for p in sorted(root.rglob("*.py"))}


def import_source(node: ast.ImportFrom, package: str) -> str:
    """The module a ``from ... import`` statement reads (relative levels resolved in ``package``)."""
    if not node.level:
        return node.module or ""
    base = package.split(".")[: len(package.split(".")) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(name: str, path: Path, known: set[str]) -> list[tuple[str, int]]:
    """(imported module of the package, line) for every import in ``path``, function level and
    ``if TYPE_CHECKING:`` blocks included (a back-reference for annotations is a cycle too: the
    runner and the plant's world builder name what they need with a ``Protocol`` or explicit
    arguments instead).

    ``from X import y`` names ``X.y`` when that is a module of the package, else ``X``.
    """
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: list[tuple[str, int]] = []
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(a.name, node.lineno) for a in node.names if a.name.split(".")[0] == PKG]
        elif isinstance(node, ast.ImportFrom):
            target = import_source(node, package)
            if target.split(".")[0] != PKG:
                continue
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                found.append((sub if sub in known else target, node.lineno))
    return found


def layer_of(name: str) -> tuple[str, int]:
    """(group, layer) of a dotted module name, from its top-level folder (the package itself: base).

    Raises ``KeyError`` for a module outside every layer folder (at the package root, or in a
    folder that is not a layer)."""
    parts = name.split(".")
    if parts == [PKG]:
        return FOLDERS["base"]
    if len(parts) < 3 and parts[-1] not in FOLDERS:
        raise KeyError(f"{name} sits at the package root: only __init__ may (put it in a layer folder)")
    if parts[1] not in FOLDERS:
        raise KeyError(f"{name} is in folder {parts[1]!r}, which is not a layer ({', '.join(FOLDERS)})")
    return FOLDERS[parts[1]]


def layering_violations(root: Path) -> list[str]:
    """Every module outside the layer folders and every import against the layering, in the
    package tree at ``root`` (one line each)."""
    modules = all_modules(root)
    known = set(modules)
    bad = []
    for name, path in modules.items():
        rel = path.relative_to(root.parent)
        try:
            src_group, src_layer = layer_of(name)
        except KeyError as e:
            bad.append(f"{rel}: {e.args[0]}")
            continue
        for target, line in imports_of(name, path, known):
            try:
                dst_group, dst_layer = layer_of(target)
            except KeyError:
                continue  # reported as its own module
            if dst_group != src_group and dst_layer >= src_layer:
                bad.append(f"{rel}:{line} {name} ({src_group}, L{src_layer}) -> {target} ({dst_group}, L{dst_layer})")
    return bad


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    """Module -> the package modules it imports (function-level and ``TYPE_CHECKING`` imports included)."""
    modules = all_modules(root)
    known = set(modules)
    return {name: {t for t, _ in imports_of(name, path, known) if t != name} for name, path in modules.items()}


def package_node(name: str) -> str:
    """The node of module ``name`` in :func:`package_graph`: a module of a sub-package below a
    layer folder (``slip_ukf_ros.core.jit.filters``) is its sub-package (``slip_ukf_ros.core.jit``);
    any other module, and a ``__main__`` (an entry point: nothing imports it), is itself."""
    parts = name.split(".")
    return ".".join(parts[:3]) if len(parts) > 3 and parts[-1] != "__main__" else name


def package_graph(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """``graph`` with every sub-package below a layer folder as one node (:func:`package_node`):
    ``core.kalman -> core.jit.filters`` and ``core.jit.warm -> core.kalman`` are two edges between
    different modules, but one circle between ``core.kalman`` and the package ``core.jit``."""
    out: dict[str, set[str]] = {}
    for name, targets in graph.items():
        node = package_node(name)
        out.setdefault(node, set()).update(package_node(t) for t in targets if package_node(t) != node)
    return out


def test_no_upward_or_sideways_import():
    bad = layering_violations(ROOT)
    assert not bad, "modules against the layering:\n" + "\n".join(bad)


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return cycles


def test_model_tracker_sits_below_its_users():
    """The model tracker (compose/) serves the live nodes and the offline re-estimation from below
    both: they import it from compose, and it imports nothing above compose."""
    tracker = f"{PKG}.compose.model_tracker"
    graph = import_graph()
    users = {m for m, deps in graph.items() if tracker in deps}
    assert {f"{PKG}.nodes.estimator", f"{PKG}.nodes.controller", f"{PKG}.analysis.reestimate"} <= users
    assert all(layer_of(u)[1] > layer_of(tracker)[1] for u in users), users
    assert all(layer_of(d)[1] <= layer_of(tracker)[1] for d in graph[tracker]), graph[tracker]


def test_find_cycles_names_a_circle():
    """The cycle finder itself: a -> b -> c -> a is found, a DAG is not."""
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def described_cycles(graph: dict[str, set[str]]) -> list[str]:
    """Every cycle of ``graph`` and of its :func:`package_graph`, each as the edges of its circle."""
    described = []
    for g in (graph, package_graph(graph)):
        for comp in find_cycles(g):
            members = set(comp)
            described.append("; ".join(sorted(f"{a} -> {b}" for a in comp for b in g[a] if b in members)))
    return described


def test_no_import_cycle():
    described = described_cycles(import_graph())
    assert not described, "import cycles:\n" + "\n".join(described)


def test_cycle_through_a_sub_package_is_seen(tmp_path):
    """A module that imports a kernel module of ``core/jit`` inside a function, while another
    module of ``core/jit`` imports it back, is a cycle (no module pair imports the other); an
    entry point ``__main__`` of the sub-package importing it is not; one-way imports are not."""
    files = {
        "core/__init__.py": "",
        "core/kalman.py": "def f():\n    from slip_ukf_ros.core.jit import filters\n",
        "core/jit/__init__.py": "",
        "core/jit/filters.py": "from slip_ukf_ros.core.jit import layout\n",
        "core/jit/layout.py": "",
        "core/jit/__main__.py": "from slip_ukf_ros.core import kalman\n",
    }
    root = _tree(tmp_path / "one_way", files)
    assert described_cycles(import_graph(root)) == []
    files["core/jit/warm.py"] = "def g():\n    from slip_ukf_ros.core.kalman import f\n"
    graph = import_graph(_tree(tmp_path / "back", files))
    assert find_cycles(graph) == [], "no cycle among modules"
    assert described_cycles(graph) == [
        "slip_ukf_ros.core.jit -> slip_ukf_ros.core.kalman; slip_ukf_ros.core.kalman -> slip_ukf_ros.core.jit"
    ]


def test_module_sizes():
    long = [
        f"{p.relative_to(ROOT.parent)}: {n} lines"
        for p in sorted(ROOT.rglob("*.py"))
        if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES
    ]
    assert not long, f"modules over {MAX_MODULE_LINES} lines:\n" + "\n".join(long)


def test_function_sizes():
    long = []
    for path in sorted(ROOT.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                first = min([node.lineno] + [d.lineno for d in node.decorator_list])
                n = node.end_lineno - first + 1
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(ROOT.parent)}:{first} {node.name}: {n} lines")
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines:\n" + "\n".join(long)


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    """A package tree named like ours under ``tmp_path`` with the given modules (path -> source)."""
    root = tmp_path / PKG
    for rel, text in {"__init__.py": "", **files}.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    return root


def test_layering_rule_sees_a_violation(tmp_path):
    """The rule itself: a core module importing base, plants importing bag, a module at the package
    root and one in a folder that is not a layer are each refused; a downward import is not."""
    root = _tree(
        tmp_path,
        {
            "core/__init__.py": "",
            "core/maths.py": "from slip_ukf_ros.base import settings\n",
            "base/__init__.py": "",
            "base/settings.py": "from slip_ukf_ros.core import maths\n",
            "plants/__init__.py": "",
            "plants/ode.py": "from slip_ukf_ros.bag import reader\n",
            "bag/__init__.py": "",
            "bag/reader.py": "from slip_ukf_ros.wire import msgs\n",
            "wire/__init__.py": "",
            "wire/msgs.py": "import slip_ukf_ros.core.maths\n",
            "sim.py": "",
            "misc/__init__.py": "",
            "misc/tool.py": "",
        },
    )
    bad = layering_violations(root)
    text = "\n".join(bad)
    assert "core/maths.py:1 slip_ukf_ros.core.maths (core, L0) -> slip_ukf_ros.base.settings (base, L1)" in text
    assert "plants/ode.py:1 slip_ukf_ros.plants.ode (plants, L3) -> slip_ukf_ros.bag.reader (bag, L3)" in text
    assert "slip_ukf_ros/sim.py: slip_ukf_ros.sim sits at the package root" in text
    assert "slip_ukf_ros/misc/tool.py: slip_ukf_ros.misc.tool is in folder 'misc'" in text
    assert not any("base/settings.py" in b or "bag/reader.py" in b or "wire/msgs.py" in b for b in bad), text
    assert layer_of(PKG) == ("base", 1)
    assert layer_of("slip_ukf_ros.core.jit.warm") == ("core", 0)
    assert layer_of("slip_ukf_ros.nodes.estimator") == layer_of("slip_ukf_ros.app.sim") == ("app", 6)


#: Underscore names that are public API: a named tuple's methods (sunder names ``_x_`` pass too).
PUBLIC_UNDERSCORE = {"_replace", "_asdict", "_fields", "_make", "_field_defaults"}
#: Calls that name an attribute by a string: ``getattr(m, "_y")``, ``monkeypatch.setattr(m, "_y", v)``,
#: ``patch("slip_ukf_ros.x._y")``.
BY_STRING = {"getattr", "setattr", "delattr", "hasattr", "patch"}


def is_private(name: str) -> bool:
    """One leading underscore, not a dunder nor a sunder (``_y``; not ``__version__``, ``_value_``)."""
    return (
        name.startswith("_") and not name.endswith("_") and not name.startswith("__") and name not in PUBLIC_UNDERSCORE
    )


def private_uses(path: Path, name: str | None, known: set[str]) -> list[str]:
    """Every private name of a package module that the source at ``path`` uses, as ``line what``.

    Caught: ``from slip_ukf_ros.x import _y``; ``m._y`` where ``m`` is bound by an import to a
    package module (``import slip_ukf_ros.x as m``, ``from slip_ukf_ros import x``, the dotted
    ``slip_ukf_ros.x._y``) or to a name defined in one (``from slip_ukf_ros.x import C``, then
    ``C._y`` or ``x.C._y``); ``getattr``/``setattr``/``monkeypatch.setattr``/``patch`` naming such
    a private by a string. ``name`` is the file's dotted module name (its own privates are its own);
    ``None`` for a test or a benchmark, whose own modules' privates are theirs to use.
    """
    tree = ast.parse(path.read_text(), str(path))
    package = "" if name is None else (name if path.name == "__init__.py" else name.rpartition(".")[0])
    bound: dict[str, str] = {}  # local name -> the package module, or module.name, it is bound to
    bad: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            bound.update(
                {a.asname or PKG: a.name if a.asname else PKG for a in node.names if a.name.split(".")[0] == PKG}
            )
        elif isinstance(node, ast.ImportFrom) and (src := import_source(node, package)).split(".")[0] == PKG:
            for a in node.names:
                if is_private(a.name) and src != name:
                    bad.append(f"{node.lineno} from {src} import {a.name}")
                bound[a.asname or a.name] = f"{src}.{a.name}"

    def owner(expr: ast.expr) -> str | None:
        """The package module (or ``module.name``) an expression such as ``m`` or ``m.C`` stands for."""
        if isinstance(expr, ast.Name):
            return bound.get(expr.id)
        if isinstance(expr, ast.Attribute) and (outer := owner(expr.value)) and not is_private(expr.attr):
            return f"{outer}.{expr.attr}"
        return None

    def foreign(dotted: str | None) -> bool:
        """Whether ``dotted`` is a package module other than this file's, or a name defined in one."""
        return bool(dotted) and dotted != name and not dotted.startswith(f"{name}.")

    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and is_private(node.attr) and foreign(where := owner(node.value)):
            bad.append(f"{node.lineno} {where}.{node.attr}")
        elif isinstance(node, ast.Call) and node.args:
            func = node.func.id if isinstance(node.func, ast.Name) else getattr(node.func, "attr", "")
            first, rest = node.args[0], node.args[1:]
            if func not in BY_STRING:
                continue
            if isinstance(first, ast.Constant) and str(first.value).startswith(f"{PKG}."):
                where, _, attr = str(first.value).rpartition(".")
            elif rest and isinstance(rest[0], ast.Constant) and isinstance(rest[0].value, str):
                where, attr = owner(first), rest[0].value
            else:
                continue
            if is_private(attr) and foreign(where):
                bad.append(f"{node.lineno} {func}({where}, {attr!r})")
    return sorted(set(bad), key=lambda use: (int(use.split()[0]), use))


def private_violations(root: Path, clients: tuple[Path, ...] = ()) -> list[str]:
    """Every private name used across modules, in the package tree at ``root`` and in the client
    folders ``clients`` (tests, benchmarks), one line each: ``path:line what``."""
    modules = all_modules(root)
    known = set(modules)
    files = [(path, name) for name, path in modules.items()]
    files += [(path, None) for folder in clients for path in sorted(folder.rglob("*.py"))]
    return [f"{path.relative_to(root.parent)}:{use}" for path, name in files for use in private_uses(path, name, known)]


def test_no_private_name_across_modules():
    """No module reaches into another's private names, nor do the tests and benchmarks."""
    bad = private_violations(ROOT, tuple(ROOT.parent / c for c in CLIENTS))
    assert not bad, "private names used outside their module:\n" + "\n".join(bad)


def test_private_rule_sees_a_violation(tmp_path):
    """The rule itself, on a tree of its own: each way of reaching a private is refused (import,
    module attribute, a class's attribute, by string, from a test), while a module's own privates,
    a dunder, a named tuple's ``_replace`` and a test helper's privates pass."""
    root = _tree(
        tmp_path,
        {
            "base/__init__.py": "",
            "base/config.py": "def _range_text(s):\n    return s\n\n\nclass Spec:\n    _kind = 1\n\n\n"
            "def text(s):\n    return _range_text(s) + Spec._kind\n",
            "nodes/__init__.py": "",
            "nodes/parameters.py": "from slip_ukf_ros.base import config as cfg\n"
            "from slip_ukf_ros.base.config import Spec, _range_text\n"
            "import slip_ukf_ros.base.config\n"
            "from slip_ukf_ros import __version__\n"
            "a = cfg._range_text('x')\nb = Spec._kind\nc = slip_ukf_ros.base.config._range_text\n"
            "d = getattr(cfg, '_range_text')\ne = cfg.Spec._kind\nf = cfg.Spec()._replace()\n",
        },
    )
    client = tmp_path / "test"
    client.mkdir()
    (client / "helpers.py").write_text("def _own():\n    return 1\n")
    (client / "test_x.py").write_text(
        "import helpers\nfrom helpers import _own\nimport slip_ukf_ros.base.config as config\n\n\n"
        "def test_it(monkeypatch):\n    monkeypatch.setattr(config, '_range_text', str)\n"
        "    monkeypatch.setattr('slip_ukf_ros.base.config._range_text', str)\n"
        "    return helpers._own(), config.text('x')\n"
    )
    bad = private_violations(root, (client,))
    assert sorted(bad) == sorted(
        [
            "slip_ukf_ros/nodes/parameters.py:2 from slip_ukf_ros.base.config import _range_text",
            "slip_ukf_ros/nodes/parameters.py:5 slip_ukf_ros.base.config._range_text",
            "slip_ukf_ros/nodes/parameters.py:6 slip_ukf_ros.base.config.Spec._kind",
            "slip_ukf_ros/nodes/parameters.py:7 slip_ukf_ros.base.config._range_text",
            "slip_ukf_ros/nodes/parameters.py:8 getattr(slip_ukf_ros.base.config, '_range_text')",
            "slip_ukf_ros/nodes/parameters.py:9 slip_ukf_ros.base.config.Spec._kind",
            "test/test_x.py:7 setattr(slip_ukf_ros.base.config, '_range_text')",
            "test/test_x.py:8 setattr(slip_ukf_ros.base.config, '_range_text')",
        ]
    ), "\n".join(bad)


def loaded_by(module: str, then: str = "") -> dict[str, bool]:
    """Which heavy libraries a fresh interpreter has loaded after importing ``module`` and running
    the statements ``then``."""
    code = (
        f"import json, sys, {module}\n{then}\n"
        "print(json.dumps({m: m in sys.modules for m in ('pybullet', 'rclpy', 'matplotlib')}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT.parent)
    return json.loads(out.stdout.strip().splitlines()[-1])


#: What the node builds at start beyond its module (estimator and controller: the model tracker,
#: which parses the URDF with Pinocchio at start; trajectory: the reference trajectory).
NODE_START = {
    "trajectory": "from slip_ukf_ros.base.config import load_config\n"
    "from slip_ukf_ros.compose.factory import make_reference_from\n"
    "make_reference_from(load_config('params/e8_bullet_high_friction.yaml').node('trajectory'))",
    "estimator": "from slip_ukf_ros.base.config import load_config\n"
    "from slip_ukf_ros.compose.model_tracker import ModelTracker\n"
    "m = ModelTracker(load_config('params/e8_bullet_high_friction.yaml').shared)\nassert m.at(0.2) is not m.base",
    "controller": "from slip_ukf_ros.base.config import load_config\n"
    "from slip_ukf_ros.compose.model_tracker import ModelTracker\n"
    "m = ModelTracker(load_config('params/e8_bullet_high_friction.yaml').shared)\nassert m.at(0.1) is not m.base",
}


@pytest.mark.parametrize("node", sorted(NODE_START))
def test_node_process_does_not_load_pybullet(node):
    """Importing the node module and building what it builds at start, on a PyBullet experiment
    (params/e8_bullet_high_friction.yaml), leaves pybullet unloaded: only the plant node needs it."""
    loaded = loaded_by(f"{PKG}.nodes.{node}", NODE_START[node])
    assert loaded["rclpy"], "the check must import the node module for real"
    assert not loaded["pybullet"], f"the {node} node process imports pybullet"


def test_offline_analysis_does_not_load_rclpy():
    loaded = loaded_by(f"{PKG}.analysis.reestimate")
    assert not loaded["rclpy"], "offline re-estimation imports rclpy"
    assert not loaded["pybullet"], "offline re-estimation of an ODE run imports pybullet"
