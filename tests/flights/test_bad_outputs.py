"""Bad output paths, thread counts and input sizes: one line and exit 2, before any sim, model or export starts."""

from __future__ import annotations

import time

import pytest

from flights.common.errors import UserError
from flights.synthetic import write_synthetic_record
from perception.registry import MAX_INPUT_PIXELS, get_card, parse_size


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    return write_synthetic_record(tmp_path_factory.mktemp("rec") / "r.mcap", n_frames=4)


@pytest.mark.parametrize(
    "argv, words",
    [
        (["fly", "--sim", "--models", "none", "--out", "/proc/x"], "--out /proc/x: cannot write there"),
        (["fly", "--sim", "--models", "none", "--out", "{file}"], "is a file, not a folder"),
        (["replay", "{rec}", "--models", "rtsmono-xs", "--out", "/proc/x/y.mcap"], "its folder /proc/x: cannot write"),
        (["replay", "{rec}", "--models", "rtsmono-xs", "--out", "{file}/y.mcap"], "is a file, not a folder"),
        (["replay", "{rec}", "--models", "rtsmono-xs", "--out", "{tmp}"], "already exists"),
        (["compare", "{rec}", "--out", "/proc/x"], "--out /proc/x: cannot write there"),
        (["replay", "{rec}", "--models", "rtsmono-xs", "--threads", "-5", "--out", "{tmp}/n.mcap"], "--threads -5"),
        (
            ["replay", "{rec}", "--models", "rtsmono-xs", "--input-size", "64000x19200", "--out", "{tmp}/n.mcap"],
            "64000x19200: larger than the 3840x2160 (4K) cap",
        ),
        (["models", "export", "rtsmono-xs", "--size", "64000x19200", "--out", "{tmp}/x.onnx"], "(4K) cap"),
        (["eval", "--data", "{rec}", "--model", "rtsmono-xs", "--input-size", "8x8"], "at least 16 pixels"),
    ],
)
def test_refused_in_one_line_before_anything_starts(cli, tmp_path, record, argv, words):
    afile = tmp_path / "afile"
    afile.write_text("mine")
    argv = [a.format(file=afile, rec=record, tmp=tmp_path) for a in argv]
    t0 = time.monotonic()
    r = cli(*argv, timeout=60)
    assert r.returncode == 2, r.stderr
    assert words in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert time.monotonic() - t0 < 30  # no sim was started and nothing was exported first
    assert afile.read_text() == "mine"


def test_sizes_are_bounded():
    assert parse_size("640x192") == (640, 192)
    assert parse_size("3840x2160") == (3840, 2160)
    for bad in ("3841x16", "3840x2161", "16x4000", "15x192", "0x0", "1234567x2"):
        with pytest.raises(UserError):
            parse_size(bad)
    assert 3840 * 2160 == MAX_INPUT_PIXELS


def test_an_export_that_cannot_fit_in_memory_is_refused_before_it_starts():
    from perception.export import available_memory_bytes, check_export_memory, export_memory_bytes

    card = get_card("rtsmono-xs").at_size(3840, 2160)
    have = available_memory_bytes()
    if have is None or have >= export_memory_bytes(card):
        pytest.skip(f"this machine has {have} bytes free, enough for a 4K export: nothing to refuse")
    with pytest.raises(UserError, match=r"needs about \d+\.\d GB of memory and \d+\.\d GB is available"):
        check_export_memory(card)
    check_export_memory(get_card("rtsmono-xs"))  # its own size fits
