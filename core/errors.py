"""The one exception family for user-facing errors.

Every message is a single line that names the file (or source) and the field it is about, so the CLI can print it
without a traceback and exit with status 2.
"""

from __future__ import annotations


class ViewpointError(Exception):
    """Base class of every error a user can cause and fix (bad files, bad flags, missing hardware)."""


class SceneError(ViewpointError):
    """A scene file is unreadable, not TOML, or fails validation."""


class RigError(ViewpointError):
    """A rig file is unreadable or fails validation, or a rig probe fails."""


class LinkError(ViewpointError):
    """A hardware link (serial port, camera) cannot be opened or has gone away."""


class SettingsError(ViewpointError):
    """A settings change (from the console or a script) names an unknown setting or an invalid value."""
