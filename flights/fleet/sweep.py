"""Sweeps: a base flight spec and the overrides that make it many flights (``uavdepth batch SWEEP.yaml``).

A sweep file::

    name: wind-by-altitude
    base: ../flights/specs/demo.yaml     # a spec file (relative to this file), or `demo`; or `spec:` inline
    fly:                                 # how each flight is flown (any of them may be overridden per flight)
      models: [rtsmono-xs]               # default: the spec's; [] records frames only
      lockstep: true                     # the sim steps only as fast as the flight keeps up: no frame dropped
      speed: 8                           # sim speed (default: the spec's)
      timeout: 900                       # wall seconds before a flight is ended (and reported failed)
      cpus: 2                            # Ray CPUs each flight holds (sim + renderer + inference)
    grid:                                # every combination of these
      vehicle.sim.wind: ["0@0", "6@270"]
      mission.route.*.alt: [30, 60]      # `*`: every route item that has an `alt`
    flights:                             # and/or a list of override sets (crossed with the grid)
      - {vehicle.sim.world_seed: 7}
      - {vehicle.sim.world_seed: 3, vehicle.sim.faults: ["gps-loss@arm+20"]}

An override's key is a dotted path into the spec's YAML (``mission.cruise_speed``,
``mission.route.2.alt``, ``camera.mount.pitch_deg``), or ``fly.<option>`` for how
that flight is flown.  Every flight's spec is validated before anything flies: a
typo in a key stops the sweep with each bad flight named, not hours into a run.

Each flight's key is a hash of its override set (not its position), so adding,
removing or reordering entries keeps the keys — and ``--resume`` — of the rest.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from flights.common.config import read_text_file
from flights.common.errors import UserError

FLY_DEFAULTS = {"models": None, "lockstep": True, "speed": None, "timeout": 1800.0, "cpus": 2.0}


@dataclass(frozen=True)
class FlightJob:
    """One flight of a sweep: its override set, the spec it makes and how it is flown."""

    key: str  # hash of the override set: stable across edits of the sweep's other flights
    name: str  # folder name: readable overrides + key
    overrides: dict  # dotted path -> value, as written (fly.* included)
    spec_yaml: str  # the complete spec, validated
    fly: dict = field(default_factory=dict)  # FLY_DEFAULTS with this flight's fly.* applied

    @property
    def factors(self) -> dict:
        """The spec overrides (what a fleet report breaks its metrics down by)."""
        return {k: v for k, v in self.overrides.items() if not k.startswith("fly.")}


@dataclass(frozen=True)
class Sweep:
    name: str
    source: str
    jobs: list[FlightJob]


def load_sweep(path: str | Path) -> Sweep:
    path = Path(path)
    doc = yaml.safe_load(read_text_file(path))
    if not isinstance(doc, dict):
        raise UserError(f"{path}: a sweep is a YAML mapping (base:, grid:, flights:)")
    unknown = set(doc) - {"name", "base", "spec", "fly", "grid", "flights"}
    if unknown:
        raise UserError(f"{path}: unknown key(s) {', '.join(sorted(unknown))} (a sweep has name, base or spec, fly, "
                        f"grid, flights)")  # fmt: skip
    return expand(doc, path)


def _base_spec(doc: dict, path: Path) -> dict:
    from flights.spec import demo_spec_path

    if ("base" in doc) == ("spec" in doc):
        raise UserError(
            f"{path}: give the base flight as `base: FILE` (or `base: demo`) or `spec:` inline, one of them"
        )
    if "spec" in doc:
        base = doc["spec"]
    else:
        ref = str(doc["base"])
        spec_file = demo_spec_path() if ref == "demo" else (path.parent / ref)
        if not spec_file.is_file():
            raise UserError(f"{path}: base: {ref}: no such spec file ({spec_file})")
        base = yaml.safe_load(read_text_file(spec_file))
    if not isinstance(base, dict):
        raise UserError(f"{path}: the base spec must be a mapping with a mission: section")
    return base


def override_sets(doc: dict, where: str) -> list[dict]:
    """The list of override sets: the ``flights`` entries, each crossed with every ``grid`` combination."""
    grid = doc.get("grid") or {}
    listed = doc.get("flights") or [{}]
    if not isinstance(grid, dict) or not all(isinstance(v, list) and v for v in grid.values()):
        raise UserError(f"{where}: grid: maps each dotted key to a non-empty list of values")
    if not isinstance(listed, list) or not all(isinstance(f, dict) for f in listed):
        raise UserError(f"{where}: flights: is a list of mappings (dotted key: value)")
    combos = [dict(zip(grid, values)) for values in itertools.product(*grid.values())]
    out = [{**entry, **combo} for entry in listed for combo in combos]
    keys = [flight_key(o) for o in out]
    if len(set(keys)) != len(keys):
        raise UserError(f"{where}: two flights have the same overrides; each flight must differ")
    return out


def flight_key(overrides: dict) -> str:
    canonical = json.dumps(overrides, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha1(canonical.encode()).hexdigest()[:10]


def apply_override(spec: dict, dotted: str, value) -> None:
    """Set ``dotted`` (``a.b.0.c``; ``*`` for every list item that has the next key) in ``spec``, in place."""
    parts = dotted.split(".")

    def walk(node, i, trail):
        key = parts[i]
        last = i == len(parts) - 1
        if isinstance(node, list):
            if key == "*":
                hits = [item for item in node if isinstance(item, dict) and (last or parts[i + 1] in item)]
                if not hits:
                    raise UserError(
                        f"{dotted}: no item of {trail or 'the spec'} has `{parts[i + 1] if not last else ''}`"
                    )
                for item in hits:
                    walk(item, i + 1, trail + "[*]")
                return
            try:
                idx = int(key)
                node[idx]  # noqa: B018 - the bounds check
            except (ValueError, IndexError):
                raise UserError(f"{dotted}: {trail} is a list of {len(node)}; `{key}` is no index of it") from None
            if last:
                node[idx] = copy.deepcopy(value)
            else:
                walk(node[idx], i + 1, f"{trail}[{idx}]")
        elif isinstance(node, dict):
            if last:
                node[key] = copy.deepcopy(value)
                return
            if node.get(key) is None:
                node[key] = {}
            walk(node[key], i + 1, f"{trail}.{key}" if trail else key)
        else:
            raise UserError(f"{dotted}: {trail} is a value, not a section")

    walk(spec, 0, "")


def _slug(overrides: dict) -> str:
    def short(v):
        if isinstance(v, (list, tuple)):
            return ",".join(short(x) for x in v) or "none"
        return str(v).replace("/", "-").replace(" ", "")

    parts = [f"{k.split('.')[-1] if k.split('.')[-1] != '*' else k}={short(v)}" for k, v in overrides.items()]
    text = "_".join(parts) or "base"
    return "".join(c if c.isalnum() or c in "=@.,-_+" else "-" for c in text)[:60]


def expand(doc: dict, path: Path) -> Sweep:
    """Every flight of the sweep, each spec built and validated (all errors reported together)."""
    from flights.spec import parse_spec

    where = str(path)
    base = _base_spec(doc, path)
    fly = {**FLY_DEFAULTS, **(doc.get("fly") or {})}
    bad_fly = set(fly) - set(FLY_DEFAULTS)
    if bad_fly:
        raise UserError(
            f"{where}: fly: unknown option(s) {', '.join(sorted(bad_fly))} (known: {', '.join(FLY_DEFAULTS)})"
        )
    jobs, problems = [], []
    for overrides in override_sets(doc, where):
        key = flight_key(overrides)
        spec = copy.deepcopy(base)
        this_fly = dict(fly)
        try:
            for dotted, value in overrides.items():
                if dotted.startswith("fly."):
                    if dotted[4:] not in FLY_DEFAULTS:
                        raise UserError(f"{dotted}: no such fly option (known: {', '.join(FLY_DEFAULTS)})")
                    this_fly[dotted[4:]] = value
                else:
                    apply_override(spec, dotted, value)
            text = yaml.safe_dump(spec, sort_keys=False)
            parse_spec(text, f"{where} flight {key}")
        except UserError as err:
            problems.append(f"  flight {json.dumps(overrides, default=str)}: {err}")
            continue
        jobs.append(FlightJob(key, f"{_slug(overrides)}-{key}", overrides, text, this_fly))
    if problems:
        raise UserError(f"{where}: {len(problems)} of the sweep's flights have a bad spec:\n" + "\n".join(problems))
    return Sweep(str(doc.get("name") or path.stem), where, jobs)
