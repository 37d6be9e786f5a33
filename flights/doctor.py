"""``uavdepth doctor``: check that every part a flight needs is installed and works here.

Each check returns (ok, detail, fix).  Required checks failing make the
command exit 1 and say what to install; optional ones (training, OpenVINO)
only inform.  Checks run in-process but import lazily, so one broken part
cannot hide the others.
"""

from __future__ import annotations

import platform
import shutil
import sys
from collections.abc import Callable
from pathlib import Path

Check = tuple[bool, str, str]


def _python() -> Check:
    ok = sys.version_info >= (3, 10)
    return ok, platform.python_version(), "use Python 3.10 or newer"


def _mavsdk() -> Check:
    import mavsdk
    from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: F401  (loads libcmavsdk.so)

    lib = next(Path(mavsdk.__file__).parent.glob("lib/libcmavsdk*"), None)
    return True, f"{getattr(mavsdk, '__version__', '?')} native library {lib.name if lib else 'loaded'}", ""


def _pymavlink() -> Check:
    import pymavlink

    return True, getattr(pymavlink, "__version__", "installed"), ""


def _jsbsim() -> Check:
    import jsbsim

    root = Path(jsbsim.get_default_root_dir())
    engines = root / "engine"
    ok = engines.is_dir()
    return ok, f"{jsbsim.__version__}, data in {root}", "reinstall jsbsim: pip install --force-reinstall jsbsim"


def _onnxruntime() -> Check:
    import onnxruntime as ort

    return True, f"{ort.__version__}, providers: {', '.join(ort.get_available_providers())}", ""


def _openvino() -> Check:
    import openvino as ov

    devices = ov.Core().available_devices
    return True, f"{ov.__version__}, devices: {', '.join(devices)}", ""


def _egl() -> Check:
    from sim.render import create_gl_context

    ctx = create_gl_context("egl")
    try:
        info = ctx.info
        return True, f"{info.get('GL_RENDERER', '?')} (OpenGL {ctx.version_code})", ""
    finally:
        ctx.release()


def _torch() -> Check:
    import torch

    return True, f"{torch.__version__} (training and export)", ""


def _disk() -> Check:
    free_gb = shutil.disk_usage(Path.cwd()).free / 1e9
    return free_gb > 1.0, f"{free_gb:.1f} GB free in {Path.cwd()}", "free some disk space for flight records"


# name, check, required?, what to install when it fails
CHECKS: list[tuple[str, Callable[[], Check], bool, str]] = [
    ("Python", _python, True, "Python >= 3.10"),
    ("MAVSDK", _mavsdk, True, "pip install 'mavsdk>=4.1'"),
    ("pymavlink", _pymavlink, True, "pip install pymavlink"),
    ("JSBSim", _jsbsim, True, "pip install jsbsim"),
    ("ONNX Runtime", _onnxruntime, True, "pip install onnxruntime"),
    ("EGL (sim camera)", _egl, True, "apt-get install libegl1 libgl1-mesa-dri  (Mesa's EGL and llvmpipe)"),
    ("Disk", _disk, True, "free disk space"),
    ("OpenVINO", _openvino, False, "pip install openvino  (optional, Intel CPUs)"),
    ("PyTorch", _torch, False, "pip install -e '.[train]'  (optional, training and export)"),
]


def run_checks() -> list[tuple[str, bool, bool, str, str]]:
    rows = []
    for name, fn, required, install in CHECKS:
        try:
            ok, detail, fix = fn()
        except Exception as exc:  # a check must never crash the doctor
            ok, detail, fix = False, f"{type(exc).__name__}: {exc}".splitlines()[0][:120], install
        rows.append((name, ok, required, detail, fix or install))
    return rows


def register(subparsers) -> None:
    p = subparsers.add_parser("doctor", help="check the environment: MAVSDK, JSBSim, ONNX Runtime, EGL, disk")
    p.set_defaults(func=_cmd_doctor)


def _cmd_doctor(args) -> int:
    from rich.console import Console
    from rich.table import Table

    rows = run_checks()
    table = Table(title="uavdepth doctor")
    for col in ("part", "status", "detail"):
        table.add_column(col)
    for name, ok, required, detail, _ in rows:
        status = "[green]ok[/]" if ok else ("[red]MISSING[/]" if required else "[yellow]optional, missing[/]")
        table.add_row(name, status, detail)
    console = Console()
    console.print(table)
    missing = [(name, fix) for name, ok, required, _, fix in rows if required and not ok]
    for name, fix in missing:
        console.print(f"[red]{name}[/] is required: {fix}")
    return 1 if missing else 0
