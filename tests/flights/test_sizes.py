"""The one WxH parser: what it accepts, and that its error names the caller's option and example."""

from __future__ import annotations

import pytest

from flights.common.errors import UserError
from flights.common.sizes import parse_wxh


@pytest.mark.parametrize("text, size", [("480x270", (480, 270)), ("640X192", (640, 192)), (" 96 x 54 ", (96, 54))])
def test_wxh_sizes_parse(text, size):
    assert parse_wxh(text, "--size") == size


@pytest.mark.parametrize("text", ["640by480", "480x", "x270", "480x270x3", "-16x270", "1234567x2", ""])
def test_anything_else_names_the_option_and_an_example(text):
    with pytest.raises(UserError, match=r"^--camera-size .*: expected WIDTHxHEIGHT, e\.g\. 640x192$"):
        parse_wxh(text, "--camera-size", example="640x192")
