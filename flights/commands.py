"""The ``uavdepth`` subcommands of the flights package: spec, fly, replay, repair, compare, demo, import.

Heavy imports stay inside the handlers so ``uavdepth --help`` is fast.
"""

from __future__ import annotations


def register(subparsers) -> None:
    import mission.cli

    mission.cli.check_flight_spec = _check_spec  # `uavdepth plan SPEC` checks the whole spec, as `spec` does
    p = subparsers.add_parser("spec", help="validate a flight spec and print it with its defaults filled in")
    p.add_argument("spec", nargs="?", help="flight spec YAML (default: the embedded demo spec)")
    p.set_defaults(func=_cmd_spec)

    p = subparsers.add_parser(
        "fly",
        help="fly a spec (simulated or real) with depth on every frame, recording everything to MCAP",
        description="Fly SPEC through the autopilot, run depth models on the camera, record to DIR/record.mcap.",
    )
    p.add_argument("spec", nargs="?", help="flight spec YAML (default: the embedded demo spec)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--sim", action="store_true",
                       help="start `uavdepth sim --camera` as a child and fly it (the default when the spec has vehicle.sim)")  # fmt: skip
    where.add_argument("--connect", metavar="URL",
                       help="a real autopilot's MAVLink URL, e.g. udpin://0.0.0.0:14540 (PX4's default; it accepts "
                            "MAVLink from anyone on the LAN, as a radio or Ethernet link needs: use "
                            "udpin://127.0.0.1:14540 when the autopilot is on this machine)")  # fmt: skip
    p.add_argument("--camera", metavar="SRC", help="sim, a device index, a video file, or an rtsp:// / GStreamer URL")
    p.add_argument("--models", metavar="A,B", help="depth models to run (comma-separated), or 'none' to record frames only")  # fmt: skip
    p.add_argument("--out", metavar="DIR", help="output folder (default: the spec's record.out)")
    p.add_argument("--force", action="store_true", help="replace DIR/record.mcap if it exists (that file only)")
    p.add_argument("--live", action="store_true", help="also stream every channel to Foxglove on ws://127.0.0.1:PORT")
    p.add_argument("--live-port", type=int, default=8765, metavar="PORT")
    p.add_argument("--live-host", default="127.0.0.1", metavar="ADDR",
                   help="address the live view listens on (default 127.0.0.1; 0.0.0.0 for a ground station on a radio "
                        "link: then anyone on that network can watch)")  # fmt: skip
    p.add_argument("--live-origin", action="append", metavar="PATTERN",
                   help="also admit browsers from this Origin (fnmatch, e.g. 'http://10.0.0.*:8080'); Foxglove's own "
                        "app and localhost are admitted by default, clients that send no Origin always")  # fmt: skip
    p.add_argument("--live-max-clients", type=int, default=8, metavar="N", help="live viewers at once (default 8)")
    p.add_argument("--live-rate", action="append", metavar="TOPIC=HZ",
                   help="most messages per second of a topic (fnmatch pattern) on the live view only, 0 for all; "
                   "repeatable (default: camera images 5 Hz, depth maps and calibration 1 Hz, depth previews and "
                   "the rest all); the record keeps every message")  # fmt: skip
    p.add_argument("--live-scale", type=float, default=1.0, metavar="S",
                   help="camera images on the live view resized by S (0.1..1, e.g. 0.5 for a radio link; their "
                        "calibration with them); the record keeps them whole")  # fmt: skip
    p.add_argument(
        "--live-jpeg-quality",
        type=int,
        default=None,
        metavar="Q",
        help="camera images on the live view as JPEG of quality Q (1..100; default: the record's)",
    )
    p.add_argument("--speed", type=float, help="sim: times real time (overrides the spec)")
    p.add_argument("--seed", type=int, help="sim: random seed (overrides the spec)")
    p.add_argument("--lockstep", action="store_true", help="sim: sim time waits for the renderer and the depth worker")
    p.add_argument("--timeout", type=float, default=None, metavar="S", help="end the flight after S seconds wall time")
    p.add_argument(
        "--tag",
        action="append",
        metavar="KEY=VALUE",
        default=[],
        help="a label for the record's `tags` metadata (repeatable), e.g. --tag site=field-3",
    )
    p.set_defaults(func=_cmd_fly)

    p = subparsers.add_parser(
        "replay",
        help="re-run depth models on a record's frames into a new record (the original is untouched)",
    )
    p.add_argument(
        "record",
        nargs="+",
        metavar="RECORD|DIR",
        help="a flight record (.mcap); several, folders of them or s3:// URLs: one Ray task per record",
    )
    p.add_argument("--models", required=True, metavar="A,B", help="models to run, comma-separated (see `uavdepth models`)")  # fmt: skip
    p.add_argument("--out", metavar="NEW", help="new record (default: RECORD.replayed.mcap next to it)")
    p.add_argument("--batch", type=int, default=8, help="frames per inference call (default 8)")
    p.add_argument("--input-size", default=None, metavar="WxH", help="network input size (default: each model's card size)")  # fmt: skip
    p.add_argument("--backend", default="auto", choices=("auto", "onnxruntime", "openvino"))
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--address", metavar="ADDR", help="many records: a Ray cluster to run on (default: this machine)")
    p.add_argument("--chunk-frames", type=int, default=None, metavar="N",
                   help="many records: replay a record of more than N frames as chunks of N on several tasks, joined "
                        "into one record (default 2000; 0: every record in one task)")  # fmt: skip
    p.set_defaults(func=_cmd_replay)

    p = subparsers.add_parser(
        "compare",
        help="compare a record's depth models: Eigen metrics, temporal consistency, FPS; metrics.json + report.html",
    )
    p.add_argument(
        "record",
        nargs="+",
        metavar="RECORD|DIR",
        help="a flight record (.mcap); several, folders of them or s3:// URLs: a fleet report over all",
    )
    p.add_argument("--reference", default="auto", metavar="truth|MODEL",
                   help="what to score against: truth (sim), a model in the record, or auto (truth if present)")  # fmt: skip
    p.add_argument("--every", type=int, default=1, metavar="N", help="score every Nth frame (default 1)")
    p.add_argument("--contact-every", type=int, default=None, metavar="N", help="contact sheet row every N frames")
    p.add_argument(
        "--out",
        metavar="DIR",
        help="report folder (default: RECORD's folder/report; a fleet: "
        "DIR/fleet-report, or ./fleet-report for several sources)",
    )
    p.add_argument("--address", metavar="ADDR", help="a fleet: the Ray cluster to score on (default: this machine)")
    p.add_argument("--bench", type=float, default=3.0, metavar="S",
                   help="afterwards time every model's network S seconds on this machine, one after another, so "
                        "their FPS compare like with like (default 3; 0: skip)")  # fmt: skip
    p.set_defaults(func=_cmd_compare)

    p = subparsers.add_parser(
        "repair",
        help="give a cut record (SIGKILL, power loss) its index and footer back, as a new file beside it",
    )
    p.add_argument("record", help="a flight record (.mcap) that did not finish")
    p.add_argument("--out", metavar="NEW", help="the repaired copy (default: RECORD.repaired.mcap next to it)")
    p.add_argument("--force", action="store_true", help="replace NEW if it exists (the original is never touched)")
    p.set_defaults(func=_cmd_repair)

    p = subparsers.add_parser(
        "calibrate",
        help="calibrate a camera from a video or an image folder of a checkerboard (OpenCV); writes the YAML a spec uses",
        description="Find an OpenCV checkerboard in the frames of VIDEO or FOLDER, calibrate, print the intrinsics, "
        "distortion and RMS reprojection error, and write a calibration a flight spec takes as camera.calibration.",
    )
    p.add_argument("source", metavar="VIDEO|FOLDER", help="a video file, or a folder of images, of the board moving")
    p.add_argument("--board", default="9x6", help="inner corners COLSxROWS (a board of 10 x 7 squares is 9x6)")
    p.add_argument("--square", type=float, required=True, metavar="M", help="side of one square, metres (e.g. 0.025)")
    p.add_argument("--out", default="camera.yaml", metavar="FILE", help="where to write it (default camera.yaml)")
    p.add_argument("--format", choices=["opencv", "ros"], default="opencv",
                   help="OpenCV FileStorage YAML (default) or ROS camera_info YAML")  # fmt: skip
    p.add_argument("--every", type=int, default=1, metavar="N", help="look at every Nth frame (default 1)")
    p.add_argument("--max-views", type=int, default=40, metavar="N", help="calibrate on at most N views (default 40)")
    p.add_argument("--k3", action="store_true", help="also fit the k3 distortion term (wide-angle lenses)")
    p.set_defaults(func=_cmd_calibrate)

    p = subparsers.add_parser(
        "demo",
        help="the main job on the embedded defaults: simulated flight, replay with Lite-Mono, compare (make demo)",
    )
    p.add_argument("--out", metavar="DIR", default="out/demo", help="output folder (default out/demo)")
    p.add_argument("--speed", type=float, default=None, help="sim speed (default: the demo spec's)")
    p.add_argument("--force", action="store_true",
                   help="replace a previous demo's files in DIR (only those: record, replay, report)")  # fmt: skip
    p.set_defaults(func=_cmd_demo)

    p = subparsers.add_parser(
        "import",
        help="build a record from a video + MAVLink .tlog / PX4 ULog, or from a KITTI raw sequence",
    )
    p.add_argument("source", help="a video file, or a KITTI raw drive folder (…/2011_09_26_drive_0001_sync)")
    p.add_argument("--log", metavar="FILE", help="telemetry for the video: a MAVLink .tlog or a PX4 .ulg")
    p.add_argument("--time-offset", type=float, default=0.0, metavar="S",
                   help="seconds to add to video times to put them on the log's clock (video t=0 at log start + S)")  # fmt: skip
    p.add_argument("--spec", help="flight spec with the camera's intrinsics and mount (default: the demo spec's)")
    p.add_argument("--out", metavar="RECORD", required=True, help="the new record (.mcap)")
    p.add_argument("--every", type=int, default=1, metavar="N", help="keep every Nth frame")
    p.add_argument("--max-frames", type=int, default=None, metavar="N")
    p.set_defaults(func=_cmd_import)


def _check_spec(path) -> None:
    from flights.spec import load_spec

    load_spec(path)


def _cmd_spec(args) -> int:
    import yaml

    from flights.common.config import to_plain
    from flights.spec import demo_spec_path, load_spec

    spec = load_spec(args.spec or demo_spec_path())
    if not args.spec:  # the embedded demo spec as written, comments and all: a starting point to copy
        print(f"# {spec.source}: valid — the embedded demo spec as written; copy it to start your own")
        print(spec.text, end="" if spec.text.endswith("\n") else "\n")
        return 0
    plain = {k: v for k, v in to_plain(spec).items() if k not in ("source", "text")}
    print(f"# {spec.source}: valid")
    print(yaml.safe_dump(plain, sort_keys=False), end="")
    return 0


def _size(text: str | None) -> tuple[int, int] | None:
    from perception.registry import parse_size

    return None if text is None else parse_size(text, "--input-size")


def _is_fleet(args) -> bool:
    """Several records, a folder, a URL or a cluster: the fleet path (one Ray task per record)."""
    from pathlib import Path

    from flights.storage import is_remote

    one = args.record[0]
    return len(args.record) > 1 or bool(args.address) or is_remote(one) or Path(one).is_dir()


def _cmd_replay(args) -> int:
    from flights.common.errors import UserError
    from flights.replay import parse_models, replay

    models = parse_models(args.models)
    if _is_fleet(args):
        from flights.fleet import replay_many

        if args.out:
            raise UserError("--out: with several records each replay goes beside its record (NAME.replayed.mcap)")
        from flights.fleet.fanout import CHUNK_FRAMES

        chunk = CHUNK_FRAMES if args.chunk_frames is None else args.chunk_frames
        if chunk < 0:
            raise UserError(f"--chunk-frames {chunk}: 0 (no chunks) or more")
        results = replay_many(args.record, models, args.address, chunk_frames=chunk, batch=args.batch,
                              input_size=_size(args.input_size), backend=args.backend, threads=args.threads)  # fmt: skip
        for r in results:
            print(f"{r.status}: {r.record}" + (f" -> {r.out}" if r.out else "") + (f" ({r.error})" if r.error else ""))
        failed = sum(r.status == "failed" for r in results)
        print(f"replayed {len(results) - failed} of {len(results)} record(s) with {', '.join(models)}")
        return 1 if failed else 0
    out = replay(
        args.record[0], models, args.out, batch=args.batch, input_size=_size(args.input_size), backend=args.backend,
        threads=args.threads,
    )  # fmt: skip
    print(f"replayed {', '.join(models)} -> {out}")
    return 0


def _cmd_calibrate(args) -> int:
    from flights.calibrate import calibrate, parse_board, write_calibration
    from flights.common.errors import UserError
    from flights.common.paths import writable_file

    if args.every < 1 or args.max_views < 3:
        raise UserError("--every must be at least 1 and --max-views at least 3")
    board = parse_board(args.board)
    out = writable_file(args.out, "--out")
    cal = calibrate(args.source, board, args.square, every=args.every, max_views=args.max_views, free_k3=args.k3)
    i = cal.intrinsics
    print(f"board {board[0]}x{board[1]} found in {cal.frames_with_board} of {cal.frames_seen} frames; "
          f"calibrated on {cal.views_used} views at {i.width}x{i.height}")  # fmt: skip
    print(f"fx {i.fx:.2f}  fy {i.fy:.2f}  cx {i.cx:.2f}  cy {i.cy:.2f}  (pixels)")
    print("distortion k1 k2 p1 p2 k3: " + " ".join(f"{d:.5f}" for d in i.distortion))
    print(f"RMS reprojection error {cal.rms_px:.3f} px" + ("  (over 1 px: check the board is flat and sharp)"
                                                        if cal.rms_px > 1.0 else ""))  # fmt: skip
    write_calibration(cal, out, args.format)
    print(f"wrote {out}  (camera.calibration: {out} in a flight spec)")
    return 0


def _cmd_repair(args) -> int:
    from flights.repair import repair

    r = repair(args.record, args.out, force=args.force)
    if r.out is None:
        print(f"{r.source}: complete (footer and index present), {r.frames} frames; nothing to repair")
        return 0
    print(f"{r.source}: record was cut at {r.cut_at_s:.1f} s; {r.frames} frames and {r.messages} messages readable")
    print(f"repaired: {r.out}  (the original is unchanged)")
    return 0


def _cmd_compare(args) -> int:
    import json
    from pathlib import Path

    from flights.common.errors import UserError
    from flights.compare import print_summary, run_compare

    if args.every < 1:
        raise UserError(f"--every {args.every}: must be at least 1")
    if not 0 <= args.bench <= 600:
        raise UserError(f"--bench {args.bench}: seconds per model, 0..600 (0: no bench)")
    if _is_fleet(args):
        return _compare_fleet(args)
    out = Path(args.out) if args.out else Path(args.record[0]).parent / "report"
    metrics, html = run_compare(args.record[0], args.reference, args.every, out, args.contact_every, bench_s=args.bench)
    print_summary(json.loads(metrics.read_text()))
    print(f"metrics: {metrics}")
    print(f"report:  {html}")
    return 0


def _compare_fleet(args) -> int:
    import json
    from pathlib import Path

    from flights.fleet import compare_many, write_fleet_report
    from flights.fleet.report import print_fleet_summary
    from flights.storage import is_remote

    one = args.record[0]
    default = Path(one) / "fleet-report" if len(args.record) == 1 and not is_remote(one) else Path("fleet-report")
    # No bench per flight: on a shared cluster the timings would compare unlike with unlike; FPS are the flights' own.
    results = compare_many(args.record, args.reference, args.every, args.address, bench_s=0.0)
    metrics, html = write_fleet_report(results, Path(args.out) if args.out else default)
    print_fleet_summary(json.loads(metrics.read_text()))
    print(f"metrics: {metrics}")
    print(f"report:  {html}")
    return 1 if any(r.status == "failed" for r in results) else 0


def _cmd_fly(args) -> int:
    from flights.fly import fly_from_args

    return fly_from_args(args)


def _cmd_demo(args) -> int:
    from flights.demo import run_demo

    return run_demo(args.out, speed=args.speed, force=args.force)


def _cmd_import(args) -> int:
    from flights.importers import import_from_args

    return import_from_args(args)


__all__ = ["register"]
