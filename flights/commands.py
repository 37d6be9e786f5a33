"""The ``uavdepth`` subcommands of the flights package: ``spec`` (check a flight spec) for now."""

from __future__ import annotations


def register(subparsers) -> None:
    p = subparsers.add_parser("spec", help="validate a flight spec and print it with its defaults filled in")
    p.add_argument("spec", nargs="?", help="flight spec YAML (default: the embedded demo spec)")
    p.set_defaults(func=_cmd_spec)


def _cmd_spec(args) -> int:
    import yaml

    from flights.common.config import to_plain
    from flights.spec import demo_spec_path, load_spec

    spec = load_spec(args.spec or demo_spec_path())
    plain = {k: v for k, v in to_plain(spec).items() if k not in ("source", "text")}
    print(f"# {spec.source}: valid")
    print(yaml.safe_dump(plain, sort_keys=False), end="")
    return 0
