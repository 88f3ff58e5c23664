"""Packaging: the installed annvs-run, the ament index entry, package.xml, the launch file, the
packages' import order."""

import ast
import os
import shutil
import subprocess
import sys
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

from annvs.paramdocs import all_schemas

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_annvs_run_is_an_installed_command():
    exe = Path(sys.executable).with_name("annvs-run")
    assert "annvs-run" in PYPROJECT["project"]["scripts"]
    out = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "--nodes" in out.stdout and "--namespace" in out.stdout


def test_pip_install_puts_annvs_in_the_ament_index(tmp_path):
    """A wheel built from a copy of the tree (no build/ left here), installed into a fresh
    prefix: get_package_share_directory('annvs') finds package.xml, the params and launch
    files. (An editable install, as ``make`` does, has no data files.)"""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "package.xml", "src", "resource", "config",
                 "launch"):
        copy = shutil.copytree if (ROOT / name).is_dir() else shutil.copy
        copy(ROOT / name, src / name, **({"ignore": shutil.ignore_patterns(
            "__pycache__", "*.egg-info")} if (ROOT / name).is_dir() else {}))
    pip = [sys.executable, "-m", "pip", "-q", "--disable-pip-version-check"]
    subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", str(src), "-w",
                    str(tmp_path / "whl")], check=True, timeout=300, cwd=src)
    wheel = next((tmp_path / "whl").glob("annvs-*.whl"))
    prefix = tmp_path / "prefix"
    subprocess.run([*pip, "install", "--no-deps", "--no-index", "--ignore-installed",
                    "--prefix", str(prefix), str(wheel)], check=True, timeout=300)
    code = ("from ament_index_python.packages import get_package_share_directory as g; "
            "print(g('annvs'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**os.environ, "AMENT_PREFIX_PATH": str(prefix)}, timeout=60)
    assert out.returncode == 0, out.stderr
    share = Path(out.stdout.strip())
    assert share == prefix / "share" / "annvs"
    for name in ("package.xml", "config/annvs.yaml", "launch/annvs.launch.py"):
        assert (share / name).read_bytes() == (ROOT / name).read_bytes(), name
    package = ET.parse(ROOT / "package.xml").getroot()
    assert package.findtext("name") == "annvs"
    assert package.findtext("version") == PYPROJECT["project"]["version"]
    assert package.find("export/build_type").text == "ament_python"


LAYERS = {  # each package and those it may import: the contract at the bottom, run_all on top
    "annvs_msgs_py": set(),
    "annvs_rclpy": {"annvs_msgs_py"},
    "annvs_sim": {"annvs_msgs_py", "annvs_rclpy"},
    "annvs_vision": {"annvs_msgs_py", "annvs_rclpy"},
    "annvs_bag": {"annvs_msgs_py", "annvs_rclpy"},
    "annvs_controller": {"annvs_msgs_py", "annvs_rclpy", "annvs_sim", "annvs_vision"},
    "annvs_scenarios": {"annvs_msgs_py", "annvs_sim", "annvs_vision", "annvs_controller"},
    "annvs_learning": {"annvs_msgs_py", "annvs_sim", "annvs_vision", "annvs_controller",
                       "annvs_scenarios"},
    "annvs": {"annvs_msgs_py", "annvs_rclpy", "annvs_sim", "annvs_vision", "annvs_bag",
              "annvs_controller", "annvs_scenarios"},
}


def _imports(path: Path) -> set[str]:
    """The top-level packages a module imports (absolute imports only)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            out.add((node.module or "").split(".")[0])
    return out


def test_every_package_imports_only_the_layers_below_it():
    """Dependencies point one way (``LAYERS``): the runtime (annvs_controller) imports none of
    the scenarios or the learning, the contract (annvs_msgs_py) none of the others."""
    packages = {p.parent.name for p in (ROOT / "src").glob("*/__init__.py")}
    assert packages == set(LAYERS)
    for pkg in packages:
        for path in (ROOT / "src" / pkg).glob("*.py"):
            used = {m for m in _imports(path) if m.startswith("annvs")} - {pkg}
            assert used <= LAYERS[pkg], (path.relative_to(ROOT), used - LAYERS[pkg])


def test_the_runtime_loads_no_torch_and_torch_is_an_extra():
    """``pip install annvs`` gives a controller without torch (``[train]`` adds it), and the
    controller node, the servo and the ANN law's inference never import it."""
    deps = PYPROJECT["project"]["dependencies"]
    assert not [d for d in deps if d.startswith("torch")]
    assert any(d.startswith("torch==") for d in PYPROJECT["project"]["optional-dependencies"]
               ["train"])
    code = ("import sys, annvs_controller.node, annvs_controller.servo, annvs_controller.ann, "
            "annvs_scenarios.episodes, annvs_learning.dataset, annvs_learning.evaluate; "
            "assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_importing_annvs_sets_no_environment_variable():
    """The environment a ROS process needs is set where a process starts
    (``annvs_rclpy.environment.setup``), not by importing a package."""
    code = ("import os; before = set(os.environ); import annvs_msgs_py.convert, "
            "annvs_rclpy.launch, annvs_rclpy.spin, annvs_controller.node, annvs_sim.node, "
            "annvs_vision.node, annvs_bag.record, annvs.run_all; "
            "assert set(os.environ) == before, set(os.environ) - before")  # cv2 edits one
    env = {k: v for k, v in os.environ.items()
           if k not in ("AMENT_PREFIX_PATH", "FASTRTPS_DEFAULT_PROFILES_FILE")}
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120, env=env)


def test_launch_file_names_the_right_executables_and_parameters():
    source = (ROOT / "launch" / "annvs.launch.py").read_text()
    tree = ast.parse(source)
    compile(tree, "annvs.launch.py", "exec")
    assert any(isinstance(n, ast.ImportFrom) and n.module == "annvs.nodes" and
               [a.name for a in n.names] == ["NODES"] for n in tree.body)  # one node table
    from annvs.nodes import NODES as nodes  # noqa: N811 (the launch file's table)

    scripts = PYPROJECT["project"]["scripts"]
    assert all(exe in scripts for exe, _ in nodes.values())
    schemas = all_schemas()
    assert {name for _, name in nodes.values()} >= set(schemas)
    overrides = next(n.value for n in ast.walk(tree) if isinstance(n, ast.Assign)
                     and getattr(n.targets[0], "id", "") == "overrides")
    for key, params in zip(overrides.keys, overrides.values, strict=True):
        name = nodes[key.value][1]
        if name in schemas:
            known = {p.name for p in schemas[name]}
            assert {k.value for k in params.keys} <= known, name
