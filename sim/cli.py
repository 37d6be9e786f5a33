"""The ``uavdepth`` subcommands of the sim package: ``sim`` (run the simulated vehicle) and ``render``.

``sim`` runs like PX4 SITL: MAVLink on UDP 14540 (API) and 14550 (GCS).
With ``--camera`` it also serves the camera stream (see :mod:`sim.camera_stream`,
whose ``add_camera_arguments`` / ``attach_camera`` this module calls).
``render`` writes one RGB + depth view of a procedural world.
"""

from __future__ import annotations


def register(subparsers) -> None:
    _register_sim(subparsers)
    _register_render(subparsers)


# --- uavdepth sim ------------------------------------------------------------


def _register_sim(subparsers) -> None:
    """``uavdepth sim``: the simulated octocopter with its PX4-style autopilot, reached over MAVLink."""
    p = subparsers.add_parser(
        "sim",
        help="run the simulated octocopter (JSBSim + PX4-style autopilot) speaking MAVLink like PX4 SITL",
        description="Run the simulated octocopter. MAVLink 2 goes out over UDP to BIND:API_PORT (MAVSDK: "
        "udpin://127.0.0.1:14540) and BIND:GCS_PORT (QGroundControl), as PX4 SITL does. Ctrl-C stops it.",
    )
    p.add_argument("--home", default="47.397742,8.545594,488.0", metavar="LAT,LON,ALT",
                   help="start position: degrees, degrees, metres AMSL (default PX4 SITL's Zurich field)")  # fmt: skip
    p.add_argument("--speed", type=float, default=1.0, metavar="X", help="sim time / wall time (default 1)")
    p.add_argument("--lockstep", action="store_true", help="sim time is the only clock: never catch up with wall time")
    p.add_argument(
        "--wind", default=None, metavar="SPEED@DIR", help="mean wind m/s @ degrees it comes from, e.g. 4@270"
    )
    p.add_argument("--no-gusts", action="store_true", help="steady wind, no Dryden turbulence")
    p.add_argument("--fault", action="append", default=[], metavar="NAME[:ARG]@T",
                   help="inject a fault at T s of sim time: gps-loss, motor-failure:N (1..8), battery-drop[:FRACTION], "
                   "link-loss[:SECONDS]; repeatable")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="random seed for sensor noise and gusts (default 0)")
    p.add_argument("--api-port", type=int, default=14540, help="MAVLink API port (default 14540)")
    p.add_argument("--gcs-port", type=int, default=14550, help="MAVLink GCS port (default 14550)")
    p.add_argument("--bind", default="127.0.0.1", help="address to send from and to (default 127.0.0.1)")
    p.add_argument(
        "--param", action="append", default=[], metavar="NAME=VALUE", help="set a parameter, e.g. NAV_DLL_ACT=0"
    )
    try:
        from sim.camera_stream import add_camera_arguments

        add_camera_arguments(p)
    except ImportError:  # the camera stream is optional
        pass
    p.set_defaults(func=_run_sim)


def _parse_home(text: str):
    from flights.common.errors import UserError
    from flights.common.frames import GeoPoint

    try:
        parts = [float(v) for v in text.split(",")]
        if len(parts) not in (2, 3):
            raise ValueError
        return GeoPoint(*parts)
    except ValueError as e:
        detail = f" ({e})" if str(e) else ""
        raise UserError(f"--home {text!r}: expected LAT,LON[,ALT] in degrees and metres{detail}") from None


def _run_sim(args) -> int:
    import signal
    import threading

    from flights.common.errors import UserError
    from sim.params import DEFS
    from sim.simulator import SimConfig, Simulator

    params = {}
    for item in args.param:
        name, _, value = item.partition("=")
        if name not in DEFS or not value:
            raise UserError(f"--param {item!r}: expected NAME=VALUE with a known parameter (e.g. MIS_TAKEOFF_ALT=10)")
        params[name] = value
    cfg = SimConfig(
        home=_parse_home(args.home), speed=args.speed, lockstep=args.lockstep, wind=args.wind,
        gusts=not args.no_gusts, seed=args.seed, faults=tuple(args.fault), bind=args.bind,
        api_port=args.api_port, gcs_port=args.gcs_port, params=params,
    )  # fmt: skip
    stop = threading.Event()

    def on_signal(signum, frame):
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        sim = Simulator(cfg)
    except OSError as e:
        raise UserError(f"cannot open MAVLink sockets on {args.bind}: {e}") from None
    camera = None
    try:
        sim.start()
        if getattr(args, "camera", False):
            from sim.camera_stream import attach_camera

            camera = attach_camera(sim, args)
        extra = f", camera tcp://{args.bind}:{args.camera_port}" if camera is not None else ""
        print(
            f"uavdepth sim: MAVLink udp {args.bind}:{args.api_port} (API) / :{args.gcs_port} (GCS), "
            f"home {cfg.home.lat:.6f},{cfg.home.lon:.6f},{cfg.home.alt:.1f}, speed {cfg.speed:g}x"
            f"{', lockstep' if cfg.lockstep else ''}{extra} — ready",
            flush=True,
        )
        while not stop.wait(0.2):
            if sim._thread is None or not sim._thread.is_alive():
                break
    finally:
        if camera is not None:
            camera.close()
        sim.stop()
    print("uavdepth sim: stopped", flush=True)
    return 0


# --- uavdepth render ---------------------------------------------------------


def _register_render(subparsers) -> None:
    """Owned by the world/camera work (issue 5)."""
