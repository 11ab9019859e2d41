"""The key expressions of a site: ``viewpoint/<site>/<kind>/<name>/<topic>``, and the checks on site and node names.

A site or node name is one key-expression chunk of letters, digits, ``_`` and ``-`` (at most
:data:`MAX_NAME_LENGTH`): no ``/`` (it would add a level), and none of Zenoh's wildcard or verbatim characters
(``*``, ``$``, ``?``, ``#``), so a name can never subscribe or publish to more than its own keys. A bad name is one
:class:`ViewpointError` line.
"""

from __future__ import annotations

import enum
import re
from typing import TypeGuard

from core.errors import ViewpointError

#: The first chunk of every key this project publishes.
ROOT = "viewpoint"

#: The longest site or node name (characters).
MAX_NAME_LENGTH = 32

#: The site used when none is given.
DEFAULT_SITE = "lab"

_NAME = re.compile(r"[A-Za-z0-9_-]+")


class Kind(enum.StrEnum):
    """The kinds of node."""

    CAMERA = "camera"
    ROBOT = "robot"


class Topic(enum.StrEnum):
    """What a node publishes or receives under its name (the key's last chunk); the table in docs/architecture.md."""

    BEARING = "bearing"  # camera -> pipeline: every frame's bearing (or none)
    VIEW = "view"  # camera -> console: a reduced JPEG of the frame, at a low rate
    COMMAND = "command"  # pipeline -> robot: velocity commands (and the operator's fault reset)
    ODOMETRY = "odometry"  # robot -> pipeline and its camera node: the pose
    STATUS = "status"  # robot -> pipeline: link, battery, fault, watchdog
    ALIVE = "alive"  # every node: a heartbeat (discovery and liveness)


def is_name(name: object) -> TypeGuard[str]:
    """Whether ``name`` is a valid site or node name."""
    return isinstance(name, str) and 0 < len(name) <= MAX_NAME_LENGTH and _NAME.fullmatch(name) is not None


def check_name(what: str, name: object) -> str:
    """``name`` if it is a valid site or node name, else a one-line ViewpointError naming ``what``."""
    if not is_name(name):
        shown = repr(name)[:40]
        raise ViewpointError(
            f"{what}: {shown} is not a name (1 to {MAX_NAME_LENGTH} letters, digits, '_' or '-'; "
            "no '/', '*', '$', '?' or '#')"
        )
    return name


def key(site: str, kind: Kind, name: str, topic: Topic) -> str:
    """The key of one node's topic, e.g. ``viewpoint/lab/camera/stationary/bearing``."""
    return f"{ROOT}/{check_name('site', site)}/{Kind(kind).value}/{check_name('name', name)}/{Topic(topic).value}"


def every(site: str, kind: Kind, topic: Topic) -> str:
    """The key expression of one topic of every node of ``kind`` on ``site`` (``viewpoint/lab/camera/*/bearing``)."""
    return f"{ROOT}/{check_name('site', site)}/{Kind(kind).value}/*/{Topic(topic).value}"


def parse(site: str, key_expr: str) -> tuple[Kind, str, Topic] | None:
    """(kind, name, topic) of a concrete key of ``site``, or None when it is not one of this project's keys."""
    parts = key_expr.split("/")
    if len(parts) != 5 or parts[0] != ROOT or parts[1] != site or not _NAME.fullmatch(parts[3]):
        return None
    try:
        return Kind(parts[2]), parts[3], Topic(parts[4])
    except ValueError:
        return None
