"""Where bearings come from: one name for each bearing source, used by the CLI, the runtime and the headless runner."""

from __future__ import annotations

import enum

from core.errors import ViewpointError


class Observations(enum.StrEnum):
    """``VISION`` renders both cameras' images and finds the person in them (correspondence); ``SIMULATED`` takes the
    true bearing from each camera plus Gaussian noise (the scene's ``[simulation] bearing_noise_deg``), no images;
    ``REMOTE`` takes them from camera nodes over Zenoh (``--zenoh``, ``app.net``)."""

    VISION = "vision"
    SIMULATED = "simulated"
    REMOTE = "remote"

    @classmethod
    def parse(cls, value: str | Observations) -> Observations:
        """The source a name stands for; "ideal" (the old name of ``SIMULATED``) is still accepted. One-line
        ViewpointError for anything else."""
        if isinstance(value, cls):
            return value
        text = "simulated" if value == "ideal" else value
        try:
            return cls(text)
        except ValueError:
            raise ViewpointError(
                f"observations: unknown observations {str(value)[:40]!r} (one of: {', '.join(o.value for o in cls)})"
            ) from None
