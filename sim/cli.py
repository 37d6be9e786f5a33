"""The ``uavdepth`` subcommands of the sim package: ``sim`` (run the simulated vehicle) and ``render``.

``sim`` runs like PX4 SITL: MAVLink on UDP 14540 (API) and 14550 (GCS).
With ``--camera`` it also serves the camera stream (:func:`add_camera_arguments`
are its options, :func:`camera_from_args` reads them, and
:func:`sim.camera_stream.attach_camera` serves it).
``render`` writes one RGB + depth view of a procedural world.
"""

from __future__ import annotations

from flights.common.frames import DEFAULT_HOME
from flights.common.types import (
    DEFAULT_CAMERA_HEIGHT,
    DEFAULT_CAMERA_HFOV_DEG,
    DEFAULT_CAMERA_PITCH_DEG,
    DEFAULT_CAMERA_WIDTH,
)

_SIZE = f"{DEFAULT_CAMERA_WIDTH}x{DEFAULT_CAMERA_HEIGHT}"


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
    p.add_argument("--home", default=f"{DEFAULT_HOME.lat},{DEFAULT_HOME.lon},{DEFAULT_HOME.alt}", metavar="LAT,LON,ALT",
                   help="start position: degrees, degrees, metres AMSL (default PX4 SITL's Zurich field)")  # fmt: skip
    p.add_argument("--speed", type=float, default=1.0, metavar="X", help="sim time / wall time (default 1)")
    p.add_argument("--lockstep", action="store_true", help="sim time is the only clock: never catch up with wall time")
    p.add_argument(
        "--wind", default=None, metavar="SPEED@DIR", help="mean wind m/s @ degrees it comes from, e.g. 4@270"
    )
    p.add_argument("--no-gusts", action="store_true", help="steady wind, no Dryden turbulence")
    p.add_argument("--fault", action="append", default=[], metavar="NAME[:ARG]@T",
                   help="inject a fault at T s of sim time from sim start (@arm+T: T s after the first arming): gps-loss, motor-failure:N (1..8), battery-drop[:FRACTION], "
                   "link-loss[:WALL_SECONDS] (like link-loss detection, its length is wall-clock time); repeatable")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="random seed for sensor noise and gusts (default 0)")
    p.add_argument("--sensor-noise", type=float, default=1.0, metavar="SCALE",
                   help="multiply every sensor's noise (IMU, GPS, baro, compass); 0 = perfect sensors (default 1)")  # fmt: skip
    p.add_argument("--api-port", type=int, default=14540, help="MAVLink API port (default 14540)")
    p.add_argument("--gcs-port", type=int, default=14550, help="MAVLink GCS port (default 14550)")
    p.add_argument("--bind", default="127.0.0.1", help="address to send from and to (default 127.0.0.1)")
    p.add_argument("--serial", metavar="pty|DEVICE", default=None,
                   help="also speak MAVLink on a serial line, as a flight controller's TELEM port: 'pty' makes a "
                   "pseudo-terminal (its path is printed; connect serial://PATH:BAUD), or a tty device such as one "
                   "end of a socat pair or a USB-serial adapter")  # fmt: skip
    p.add_argument("--flavour", choices=["px4", "ardupilot"], default="px4",
                   help="speak as PX4 (default) or as ArduCopter: heartbeat, Copter mode numbers, mission item 0 = "
                   "home, GUIDED takeoff, AUTO started by MISSION_START, ArduPilot parameter names")  # fmt: skip
    p.add_argument("--signing", metavar="PASSPHRASE", default=None,
                   help="MAVLink 2 signing with the key SHA-256(PASSPHRASE), as MAVProxy's `signing setup`: every message "
                   "is signed and unsigned ones are ignored (or set UAVDEPTH_MAVLINK_SIGNING; the command line is "
                   "visible to other users). MAVSDK-Python cannot sign, so `uavdepth mission`/`fly` cannot drive a "
                   "signing sim; pymavlink and MAVProxy can")  # fmt: skip
    p.add_argument("--estimator-origin", metavar="N,E[,D]", default="0,0",
                   help="where the estimator's local frame has its origin, metres north,east(,down) of home "
                   "(default 0,0: at home). A real PX4 sets it at the first GPS fix, wherever the vehicle was "
                   "powered on; LOCAL_POSITION_NED, ODOMETRY and HOME_POSITION's x/y/z are then relative to it, "
                   "and GPS_GLOBAL_ORIGIN says where it is")  # fmt: skip
    p.add_argument("--baud", type=int, default=921600, help="the serial line's baud rate (default 921600)")
    p.add_argument("--tcp-port", type=int, default=None, metavar="PORT",
                   help="also serve MAVLink on a TCP port of --bind, one client at a time (ArduPilot SITL uses 5760; "
                   "connect tcpout://HOST:PORT)")  # fmt: skip
    p.add_argument(
        "--param", action="append", default=[], metavar="NAME=VALUE", help="set a parameter, e.g. NAV_DLL_ACT=0"
    )
    add_camera_arguments(p)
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


def _signing_key(args) -> bytes | None:
    import os

    from sim.mavlink import signing_key_from_passphrase

    passphrase = args.signing if args.signing is not None else os.environ.get("UAVDEPTH_MAVLINK_SIGNING")
    return None if passphrase is None else signing_key_from_passphrase(passphrase)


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
        gusts=not args.no_gusts, seed=args.seed, faults=tuple(args.fault), bind=args.bind, sensor_noise=args.sensor_noise,
        api_port=args.api_port, gcs_port=args.gcs_port, params=params, serial=args.serial, baud=args.baud,
        tcp_port=args.tcp_port, flavour=args.flavour, signing_key=_signing_key(args),
        estimator_origin=parse_estimator_origin(args.estimator_origin),
    )  # fmt: skip
    stop = threading.Event()

    def on_signal(signum, frame):
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    sim = Simulator(cfg)  # a port in use, a serial device that is not there: one UserError
    camera = None
    try:
        sim.start()
        if getattr(args, "camera", False):
            from sim.camera_stream import attach_camera

            camera = attach_camera(sim, args)
        extra = f", camera tcp://{args.bind}:{args.camera_port}" if camera is not None else ""
        ep = sim.endpoint
        serial, tcp = (ep.link("serial"), ep.link("tcp")) if ep is not None else (None, None)
        if serial is not None:
            extra += f", MAVLink serial {serial.path} at {serial.baud} baud (serial://{serial.path}:{serial.baud})"
        if tcp is not None:
            extra += f", MAVLink tcp {args.bind}:{tcp.local_port} (tcpout://{args.bind}:{tcp.local_port})"
        print(
            f"uavdepth sim: MAVLink udp {args.bind}:{args.api_port} (API) / :{args.gcs_port} (GCS), "
            f"home {cfg.home.lat:.6f},{cfg.home.lon:.6f},{cfg.home.alt:.1f}, speed {cfg.speed:g}x"
            f"{', lockstep' if cfg.lockstep else ''}{', as ArduCopter' if cfg.flavour == 'ardupilot' else ''}"
            f"{', MAVLink 2 signed' if cfg.signing_key else ''}{extra} — ready",
            flush=True,
        )
        while not stop.wait(0.2):
            if not sim.running:  # the sim thread died: stop() below re-raises its error
                break
    finally:
        if camera is not None:
            camera.close()
        sim.stop()
    print("uavdepth sim: stopped", flush=True)
    return 0


# --- the camera and world options (uavdepth sim --camera, uavdepth render) -----


def add_camera_arguments(parser) -> None:
    """The camera options of ``uavdepth sim``."""
    from sim.camera_stream.protocol import DEFAULT_PORT

    g = parser.add_argument_group("camera", "the simulated flight camera and its loopback stream")
    g.add_argument("--camera", action="store_true", help="render the camera and serve it on tcp://127.0.0.1:PORT")
    g.add_argument(
        "--camera-port", type=int, default=DEFAULT_PORT, metavar="PORT", help=f"stream port (default {DEFAULT_PORT})"
    )
    g.add_argument(
        "--camera-rate", type=float, default=10.0, metavar="HZ", help="frames per second of sim time (default 10)"
    )
    g.add_argument("--camera-size", default=_SIZE, metavar="WxH", help=f"image size (default {_SIZE})")
    g.add_argument(
        "--camera-hfov",
        type=float,
        default=DEFAULT_CAMERA_HFOV_DEG,
        metavar="DEG",
        help=f"horizontal field of view (default {DEFAULT_CAMERA_HFOV_DEG:g})",
    )
    g.add_argument(
        "--camera-pitch",
        type=float,
        default=DEFAULT_CAMERA_PITCH_DEG,
        metavar="DEG",
        help=f"mount pitch, negative looks down (default {DEFAULT_CAMERA_PITCH_DEG:g})",
    )
    g.add_argument(
        "--camera-mount", default="0,0,0", metavar="X,Y,Z[,YAW,ROLL]",
        help="the camera's optical centre on the vehicle, body FRD metres, and its yaw and roll in degrees (default "
        "0,0,0: at the centre of mass, looking forward)",
    )  # fmt: skip
    g.add_argument(
        "--camera-noise", type=float, default=0.0, metavar="DN", help="sensor read noise, 8-bit levels (default 0)"
    )
    g.add_argument(
        "--camera-depth-codec",
        choices=("raw", "zlib"),
        default="raw",
        help="how truth depth travels: raw float32 (default, best on loopback) or zlib (about half the bytes)",
    )
    _add_world_arguments(g, "fly in this mesh (OBJ/GLB, metres, around home) instead")


def _add_world_arguments(parser, mesh_help: str) -> None:
    """``--world SEED`` and ``--world-mesh FILE``, read by :func:`world_from_args`."""
    from sim.world import DEFAULT_WORLD_SEED

    parser.add_argument(
        "--world",
        type=int,
        default=DEFAULT_WORLD_SEED,
        metavar="SEED",
        help=f"which procedural city (default {DEFAULT_WORLD_SEED})",
    )
    parser.add_argument("--world-mesh", default=None, metavar="FILE", help=mesh_help)


def world_from_args(args, home):
    """The World the options name: the user's mesh, or the procedural city of ``--world``."""
    from sim.city import build_city
    from sim.world import load_mesh_world

    return load_mesh_world(args.world_mesh, home) if args.world_mesh else build_city(args.world, home=home)


def _parse_size(text: str, option: str) -> tuple[int, int]:
    """A WxH image size the sim can render."""
    from flights.common.errors import UserError
    from flights.common.sizes import parse_wxh

    w, h = parse_wxh(text, option, example="480x270")
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise UserError(f"{option} {text!r}: width and height must be 16..8192 pixels")
    return w, h


def camera_from_args(args, home=None):
    """(World, SimCamera) from the parsed camera options; bad values raise UserError."""
    import numpy as np

    from flights.common.errors import UserError
    from flights.common.frames import CameraMount
    from flights.common.types import Intrinsics
    from sim.camera import SimCamera
    from sim.world import DEFAULT_HOME

    w, h = _parse_size(args.camera_size, "--camera-size")
    if not 1.0 <= args.camera_hfov <= 170.0:
        raise UserError(f"--camera-hfov {args.camera_hfov}: must be 1..170 degrees")
    if not -90.0 <= args.camera_pitch <= 90.0:
        raise UserError(f"--camera-pitch {args.camera_pitch}: must be -90..90 degrees")
    if not 0.0 < args.camera_rate <= 120.0:
        raise UserError(f"--camera-rate {args.camera_rate}: must be in (0, 120] Hz")
    if args.camera_noise < 0:
        raise UserError(f"--camera-noise {args.camera_noise}: must be >= 0")
    world = world_from_args(args, home or DEFAULT_HOME)
    intr = Intrinsics.from_hfov(w, h, np.deg2rad(args.camera_hfov))
    n = args.camera_mount.count(",") + 1
    m = _floats(
        args.camera_mount, n if n in (3, 5) else 3, "--camera-mount", "X,Y,Z or X,Y,Z,YAW,ROLL, e.g. 0.15,0,0.05"
    )
    yaw, roll = (m[3], m[4]) if len(m) == 5 else (0.0, 0.0)
    mount = CameraMount(
        (m[0], m[1], m[2]), pitch=np.deg2rad(args.camera_pitch), yaw=np.deg2rad(yaw), roll=np.deg2rad(roll)
    )
    cam = SimCamera(world, intr, mount, args.camera_rate, noise=args.camera_noise or None, seed=args.world)
    return world, cam


# --- uavdepth render ---------------------------------------------------------


def _register_render(subparsers) -> None:
    """``uavdepth render``: one RGB | depth view of a world, for a person to judge."""
    p = subparsers.add_parser(
        "render",
        help="render one view of the procedural world: RGB and colourised depth side by side",
        description=(
            "Render the sim camera's view of a procedural city (or your mesh) and write RGB | colourised depth "
            "side by side.  Without --pose it looks north from 40 m above the world's centre, pitched down 15 deg."
        ),
    )
    _add_world_arguments(p, "render this mesh (OBJ/GLB, metres around home) instead")
    p.add_argument(
        "--pose",
        default=None,
        metavar="LAT,LON,ALT,YAW,PITCH",
        help="camera position (deg, deg, m AMSL) and yaw/pitch in degrees (yaw from north, clockwise; pitch negative looks down)",
    )
    p.add_argument(
        "--home",
        default=None,
        metavar="LAT,LON,ALT",
        help=f"the world's centre (default PX4 SITL home {DEFAULT_HOME.lat},{DEFAULT_HOME.lon},{DEFAULT_HOME.alt:g})",
    )
    p.add_argument("--size", default=_SIZE, metavar="WxH", help=f"image size (default {_SIZE})")
    p.add_argument("--hfov", type=float, default=DEFAULT_CAMERA_HFOV_DEG, metavar="DEG",
                   help=f"horizontal field of view (default {DEFAULT_CAMERA_HFOV_DEG:g})")  # fmt: skip
    p.add_argument("--out", default="view.png", metavar="PNG", help="where to write the picture (default view.png)")
    p.set_defaults(func=_render)


def parse_estimator_origin(text: str) -> tuple[float, float, float]:
    """``--estimator-origin N,E[,D]`` (metres from home) as (north, east, down)."""
    n = 3 if text.count(",") == 2 else 2
    values = _floats(text, n, "--estimator-origin", "N,E or N,E,D in metres from home, e.g. 35,-20")
    return (values[0], values[1], values[2] if n == 3 else 0.0)


def _floats(text: str, n: int, option: str, expected: str) -> list[float]:
    import math

    from flights.common.errors import UserError

    parts = [x.strip() for x in text.split(",")]
    try:
        values = [float(x) for x in parts]
    except ValueError:
        values = []
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise UserError(f"{option} {text!r}: expected {expected}")
    return values


def _render(args) -> int:
    import math
    import os
    from pathlib import Path

    import cv2
    import numpy as np

    from flights.common.depth_colours import colourize_depth, depth_legend
    from flights.common.errors import UserError
    from flights.common.frames import CameraMount, GeoPoint, camera_pose_ned, geodetic_to_ned, quat_from_euler
    from flights.common.types import Intrinsics
    from sim.render import Renderer
    from sim.world import DEFAULT_HOME

    home = DEFAULT_HOME
    if args.home:
        lat, lon, alt = _floats(args.home, 3, "--home", "LAT,LON,ALT in degrees and metres, e.g. 47.3977,8.5456,488")
        try:
            home = GeoPoint(lat, lon, alt)
        except ValueError as err:
            raise UserError(f"--home {args.home!r}: {err}") from None
    pose_help = "LAT,LON,ALT,YAW,PITCH (degrees, degrees, metres AMSL, degrees, degrees), e.g. 47.3977,8.5456,528,0,-15"
    if args.pose:
        lat, lon, alt, yaw, pitch = _floats(args.pose, 5, "--pose", pose_help)
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise UserError(f"--pose {args.pose!r}: latitude must be -90..90 and longitude -180..180 degrees")
        if not -90 <= pitch <= 90:
            raise UserError(f"--pose {args.pose!r}: pitch must be -90..90 degrees")
        position = geodetic_to_ned(lat, lon, alt, home)
    else:
        position, yaw, pitch = np.array([0.0, 0.0, -40.0]), 0.0, -15.0
    w, h = _parse_size(args.size, "--size")
    if not 1.0 <= args.hfov <= 170.0:
        raise UserError(f"--hfov {args.hfov}: must be 1..170 degrees")
    out = Path(args.out)
    if out.suffix.lower() not in (".png", ".jpg", ".jpeg"):
        raise UserError(f"--out {out}: give a .png (or .jpg) file name")
    if not out.parent.is_dir():
        raise UserError(f"--out {out}: the folder {out.parent} does not exist")
    if not os.access(out.parent, os.W_OK) or (out.exists() and not os.access(out, os.W_OK)):
        raise UserError(f"--out {out}: cannot write it (is the folder writable?)")
    world = world_from_args(args, home)
    intr = Intrinsics.from_hfov(w, h, math.radians(args.hfov))
    pose = camera_pose_ned(
        position, quat_from_euler(0.0, 0.0, math.radians(yaw)), CameraMount(pitch=math.radians(pitch))
    )
    with Renderer(world, w, h) as r:
        rgb, depth = r.render(intr.K, pose)
    colour, near, far = colourize_depth(depth)
    picture = np.concatenate([rgb, colour], axis=1)
    legend = np.concatenate([np.zeros((22, w, 3), np.uint8), depth_legend(w, near, far)], axis=1)
    picture = np.concatenate([picture, legend], axis=0)
    try:
        ok = cv2.imwrite(str(out), np.ascontiguousarray(picture[..., ::-1]))
    except cv2.error:
        ok = False
    if not ok:
        raise UserError(f"--out {out}: cannot write it (is the folder writable?)")
    sky = float(np.isinf(depth).mean())
    where = f"world {args.world_mesh}" if args.world_mesh else f"city seed {args.world}"
    print(
        f"wrote {out}: {w}x{h} RGB | depth ({near:.1f}-{far:.0f} m, {sky:.0%} sky), {where}, {world.triangles} triangles"
    )
    return 0
