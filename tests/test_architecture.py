"""Architecture rules: torch stays out of flying, and package dependencies point one way."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Which uavdepth packages each package may import (flights.common is shared by all).
ALLOWED = {
    "mission": {"mission", "flights.common"},
    "perception": {"perception", "flights.common"},
    "sim": {"sim", "flights.common"},
    "flights": {"flights", "mission", "perception", "sim"},
}
OURS = ("mission", "perception", "sim", "flights")


def _imports(path: Path):
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module


@pytest.mark.parametrize("package", OURS)
def test_dependencies_point_one_way(package):
    bad = []
    for path in (ROOT / package).rglob("*.py"):
        rel = path.relative_to(ROOT)
        is_common = rel.parts[:2] == ("flights", "common")
        for mod in _imports(path):
            top = mod.split(".")[0]
            if top not in OURS:
                continue
            allowed = {"flights.common"} if is_common else ALLOWED[package]
            if not any(mod == a or mod.startswith(a + ".") for a in allowed):
                bad.append(f"{rel} imports {mod}")
    assert not bad, "\n".join(bad)


def test_flying_does_not_import_torch():
    code = (
        "import sys, mission, sim, flights, flights.cli, flights.common, perception\n"
        "import importlib\n"
        "for m in ('perception.runtime', 'flights.record', 'flights.fly', 'sim.vehicle', 'mission.autopilot'):\n"
        "    try:\n"
        "        importlib.import_module(m)\n"
        "    except ModuleNotFoundError as e:\n"
        "        if e.name != m: raise\n"
        "flights.cli.build_parser()\n"
        "print('torch' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
