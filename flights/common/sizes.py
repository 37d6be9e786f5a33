"""Image sizes written WIDTHxHEIGHT ("480x270"): the one parser behind every size option and config value.

Each caller names what it parses (``--camera-size``, ``input_size``) and checks
its own bounds: a sim camera and a depth network accept different sizes.
"""

from __future__ import annotations

import re

from flights.common.errors import UserError

# at most 6 digits a side: no size is that large, and it keeps int() off absurd inputs
_WXH = re.compile(r"\s*(\d{1,6})\s*[xX]\s*(\d{1,6})\s*")


def parse_wxh(text: str, what: str, example: str = "480x270") -> tuple[int, int]:
    """'640x192' -> (640, 192); anything else is a UserError naming ``what`` and showing ``example``."""
    m = _WXH.fullmatch(str(text))
    if not m:
        raise UserError(f"{what} {text!r}: expected WIDTHxHEIGHT, e.g. {example}")
    return int(m.group(1)), int(m.group(2))
