"""``uavdepth import`` from the command line's arguments."""

from __future__ import annotations

from pathlib import Path

from flights.common.errors import UserError
from flights.importers.kitti_raw import import_kitti
from flights.importers.video import import_video


def import_from_args(args) -> int:
    src = Path(args.source)
    if args.every < 1:
        raise UserError(f"--every {args.every}: must be at least 1")
    if not src.exists():
        raise UserError(f"{src}: no such file or folder")
    if src.is_dir():
        if args.log:
            raise UserError("--log is for a video; a KITTI drive folder carries its own OXTS poses")
        counts = import_kitti(src, args.out, every=args.every, max_frames=args.max_frames)
    else:
        from flights.spec import load_demo_spec, load_spec

        spec = load_spec(args.spec) if args.spec else load_demo_spec()
        counts = import_video(
            src, args.log, args.out, intrinsics=spec.camera.camera_intrinsics(), mount=spec.camera.mount.mount(),
            time_offset_s=args.time_offset, every=args.every, max_frames=args.max_frames,
        )  # fmt: skip
    print(f"imported {counts['frames']} frames -> {args.out} ({', '.join(f'{k}={v}' for k, v in counts.items())})")
    return 0
