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


def test_the_bottom_package_imports_none_above_it():
    """annvs_msgs_py is imported by every other package and imports none of them."""
    above = {"annvs", "annvs_sim", "annvs_vision", "annvs_controller", "annvs_bag"}
    for path in (ROOT / "src" / "annvs_msgs_py").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module or ""]
            else:
                continue
            assert not {n.split(".")[0] for n in names} & above, (path.name, names)


def test_launch_file_names_the_right_executables_and_parameters():
    source = (ROOT / "launch" / "annvs.launch.py").read_text()
    tree = ast.parse(source)
    compile(tree, "annvs.launch.py", "exec")
    nodes = next(ast.literal_eval(n.value) for n in tree.body if isinstance(n, ast.Assign)
                 and n.targets[0].id == "NODES")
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
