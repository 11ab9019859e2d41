"""Keys and sessions (app/net/keys.py, app/net/session.py): names, loopback-only configs, site isolation on the wire."""

from __future__ import annotations

import ipaddress
import json
import threading

import pytest
from hypothesis import given
from hypothesis import strategies as st
from zenoh_support import KEY, free_port, options

from app.net.envelope import SiteKey
from app.net.keys import Kind, Topic, check_name, every, key, parse
from app.net.session import Bus, NetOptions, check_endpoint, session_config_json
from core.errors import ViewpointError
from core.messages import Bearing

pytest.importorskip("zenoh")


@pytest.mark.parametrize("bad", ["", "a/b", "*", "**", "a*", "$x", "a?", "#", "x" * 33, "lab ", "é", 7, None])
def test_a_bad_name_is_one_error_line(bad: object) -> None:
    with pytest.raises(ViewpointError) as info:
        check_name("site", bad)
    assert "\n" not in str(info.value) and str(info.value).startswith("site: ")


def test_keys_and_their_parse() -> None:
    k = key("lab", Kind.CAMERA, "stationary", Topic.BEARING)
    assert k == "viewpoint/lab/camera/stationary/bearing"
    assert parse("lab", k) == (Kind.CAMERA, "stationary", Topic.BEARING)
    assert parse("other", k) is None
    assert parse("lab", "viewpoint/lab/camera/*/bearing") is None
    assert parse("lab", "viewpoint/lab/camera/x/nothing") is None
    assert every("lab", Kind.ROBOT, Topic.STATUS) == "viewpoint/lab/robot/*/status"
    with pytest.raises(ViewpointError):
        key("lab", Kind.ROBOT, "a/b", Topic.STATUS)


@given(st.lists(st.tuples(st.sampled_from(["tcp", "udp", "tls"]),
                          st.one_of(st.ip_addresses().map(str), st.sampled_from(["localhost", "lab.example"])),
                          st.integers(0, 70000)), max_size=4),
       st.booleans())
def test_a_loopback_only_config_never_holds_another_address(entries: list[tuple[str, str, int]], listen: bool) -> None:
    """Whatever endpoints it is given, a loopback-only config either refuses them or holds loopback TCP only, and
    never turns on multicast scouting."""
    eps = tuple(f"{proto}/{'[' + host + ']' if ':' in host else host}:{port}" for proto, host, port in entries)
    opts = NetOptions("lab", KEY, eps if listen else (), () if listen else eps, loopback_only=True)
    try:
        config = session_config_json(opts)
    except ViewpointError:
        return
    assert config["scouting/multicast/enabled"] == "false" and config["scouting/gossip/enabled"] == "false"
    for entry in json.loads(config["listen/endpoints"]) + json.loads(config["connect/endpoints"]):
        proto, _, rest = entry.partition("/")
        host = rest.rpartition(":")[0].strip("[]")
        assert proto == "tcp" and ipaddress.ip_address(host).is_loopback


def test_endpoint_checks() -> None:
    assert check_endpoint("tcp/127.0.0.1:7447", True) == "tcp/127.0.0.1:7447"
    assert check_endpoint("tcp/[::1]:7447", True) == "tcp/[::1]:7447"
    assert check_endpoint("tcp/10.0.0.5:7447", False) == "tcp/10.0.0.5:7447"
    for bad in ("tcp/10.0.0.5:7447", "tcp/224.0.0.224:7446", "udp/127.0.0.1:7447", "tcp/localhost:7447",
                "tcp/127.0.0.1:0", "tcp/127.0.0.1", "127.0.0.1:7447", "tcp/127.0.0.1:99999"):
        with pytest.raises(ViewpointError):
            check_endpoint(bad, True)


class Inbox:
    def __init__(self) -> None:
        self.got: list[object] = []
        self.event = threading.Event()

    def __call__(self, message: object) -> None:
        self.got.append(message)
        self.event.set()


@pytest.mark.wallclock
def test_site_isolation_on_the_same_ports() -> None:
    """A node of another site (own key) and one of the same site with a wrong key, both connected to the receiver,
    are ignored; the receiver's own site is heard."""
    port = free_port()
    receiver = Bus(options(port), "console")
    others = [Bus(options(free_port(), (port,), site="other"), "stationary"),
              Bus(options(free_port(), (port,), key=SiteKey(b"not the lab's key, though long")), "stationary"),
              Bus(options(free_port(), (port,)), "stationary")]
    try:
        inbox = Inbox()
        receiver.subscribe("viewpoint/*/camera/*/bearing", Bearing | None, inbox)
        b = Bearing("stationary", (1.0, 1.0), 0.0, 0.0)
        for _ in range(200):  # until the last (good) sender's routes are up; the others had the same chance
            for bus in others:
                bus.publish(key(bus.site, Kind.CAMERA, "stationary", Topic.BEARING), Bearing | None, b)
            if inbox.event.wait(0.05):
                break
        assert inbox.got, "the lab's own node was never heard"
        for bus in others[:2]:
            bus.publish(key(bus.site, Kind.CAMERA, "stationary", Topic.BEARING), Bearing | None, b)
        others[2].publish(key("lab", Kind.CAMERA, "stationary", Topic.BEARING), Bearing | None, b)
        for _ in range(100):
            if receiver.accepted >= 2:
                break
            inbox.event.clear()
            inbox.event.wait(0.05)
        assert all(m.sender == "stationary" and m.key.startswith("viewpoint/lab/") for m in inbox.got)  # type: ignore[attr-defined]
        assert receiver.rejected["bad MAC"] >= 2 and set(receiver.rejected) == {"bad MAC"}
    finally:
        for bus in (receiver, *others):
            bus.close()
