"""MAVLink 2 signing in the sim (`uavdepth sim --signing PASSPHRASE`): signed out, unsigned or wrongly signed in ignored.

The client is pymavlink with the same key (as MAVProxy's `signing setup PASSPHRASE` makes it: SHA-256 of the
passphrase); a client without the key, or with another, is ignored however well-formed its commands are.
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from sim import SimConfig, Simulator  # noqa: E402
from sim.mavlink import signing_key_from_passphrase  # noqa: E402
from tests.helpers import free_udp_port  # noqa: E402

M = mavutil.mavlink


def _client(port: int, key: bytes | None):
    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    if key is not None:
        m.setup_signing(key, sign_outgoing=True)
    return m


def _arm_ack(m, timeout: float = 3.0, tries: int = 3):
    """The COMMAND_ACK of an arm command, sent up to ``tries`` times (as a ground station retransmits), or None."""
    deadline = time.monotonic() + 5
    while getattr(m, "last_address", None) is None and time.monotonic() < deadline:
        m.recv_msg()  # udpin answers where datagrams come from: learn the sim's address first
        time.sleep(0.01)
    for confirmation in range(tries):
        m.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, confirmation, 1, 0, 0, 0, 0, 0, 0)
        deadline = time.monotonic() + timeout / tries
        while time.monotonic() < deadline:
            ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.3)
            if ack is not None and ack.command == M.MAV_CMD_COMPONENT_ARM_DISARM:
                return ack
    return None


def test_only_messages_signed_with_the_key_command_the_sim_and_all_it_sends_is_signed():
    key = signing_key_from_passphrase("correct horse battery staple")
    port = free_udp_port()
    with Simulator(SimConfig(speed=4.0, api_port=port, gcs_port=None, signing_key=key)) as sim:
        deadline = time.monotonic() + 30
        while sim.autopilot.arming_check() and time.monotonic() < deadline:
            time.sleep(0.1)
        for wrong in (None, signing_key_from_passphrase("another passphrase")):
            m = _client(port, wrong)
            try:
                hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=3)
                # without a key the sim's signed messages still parse (signing authenticates, it does not hide);
                # with another key the client refuses them as the sim refuses its commands
                assert (hb is not None) == (wrong is None)
                assert _arm_ack(m, 2.0) is None and not sim.autopilot.armed  # ignored, not even refused
            finally:
                m.close()
        m = _client(port, key)
        try:
            assert _arm_ack(m).result == M.MAV_RESULT_ACCEPTED and sim.autopilot.armed
            assert m.mav.signing.goodsig_count > 0 and m.mav.signing.badsig_count == 0  # the sim signs with it
        finally:
            m.close()


def test_the_passphrase_makes_mavproxys_key():
    import hashlib

    assert signing_key_from_passphrase("abc") == hashlib.sha256(b"abc").digest()


def test_the_signing_clock_follows_the_wall_clock_not_the_message_count():
    """A receiver refuses a signed stream over a minute behind its own clock: a link's timestamp must keep up."""
    from sim.mavlink.link import SIGNING_EPOCH
    from sim.mavlink.link import Link as _Link
    from sim.mavlink.transports import UdpTransport

    link = _Link("api", UdpTransport("127.0.0.1", free_udp_port()), {}, signing_key_from_passphrase("k"))
    try:
        link.out.signing.timestamp -= 120 * 100_000  # as if it had counted up only by messages for two minutes
        link.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_OCTOROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 0, 3))
        now = (time.time() - SIGNING_EPOCH) * 1e5
        assert abs(link.out.signing.timestamp - now) < 100_000  # within a second of the wall clock
    finally:
        link.close()
