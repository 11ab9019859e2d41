"""The MCAP file of a run: channels registered on first use, chunks closed at least every ``FLUSH_PERIOD_S``, and
a size cap after which nothing more is written and the file is finished cleanly.

Why chunks are closed so often: a chunk reaches the file only when it is closed, so the period bounds what a
``kill -9`` loses. Chunks are zstd-compressed and indexed, and every flush pushes the bytes to the operating system
(``kill -9`` cannot lose what the kernel holds; a power cut can, which fsync would cover at a cost per second).
The period is measured on both the run's clock and the wall clock (a headless run goes faster than real time, so
one second of its simulated time may be a tenth of a wall second, and vice versa for a stalled console).

The cap counts the file as written so far, the messages waiting in the open chunk (uncompressed, an upper bound)
and room for the summary written by ``finish``, so a finished file never exceeds it.

Not thread-safe: one thread writes (the headless loop, or the console's recorder thread).
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO

from mcap.writer import CompressionType, Writer

from app.recording.messages import TOPICS, all_schemas

log = logging.getLogger("viewpoint")

#: A chunk is closed (and the file flushed) at least this often, in run time and in wall time (s).
FLUSH_PERIOD_S = 0.5
#: Bytes a message adds besides its data (record headers, message index entries), a generous bound.
MESSAGE_OVERHEAD = 64
#: Bytes the summary needs besides one chunk index per chunk: schemas, channels, statistics, footer.
SUMMARY_BASE = 16 * 1024
#: Bytes of summary per chunk written (its chunk index, with an offset per channel).
SUMMARY_PER_CHUNK = 64 + 16 * len(TOPICS)


class McapSink:
    """Writes JSON messages to ``path`` (a new file) until ``close`` or until ``max_bytes`` would be passed.

    ``on_stop(reason)`` is called once when writing stops for any reason other than ``close`` (size cap, disk
    error). ``wall`` is the wall clock (injectable for tests). Raises OSError if the file cannot be created.
    """

    def __init__(self, path: Path, max_bytes: int, metadata: dict[str, str], attachments: dict[str, bytes],
                 on_stop: Callable[[str], None], wall: Callable[[], float] = time.monotonic) -> None:
        if max_bytes <= 0:
            raise ValueError(f"max_bytes must be positive, got {max_bytes}")
        self.path = path
        self.max_bytes = max_bytes
        self._on_stop = on_stop
        self._wall = wall
        self._file: IO[bytes] | None = path.open("xb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD, chunk_size=4 * 1024 * 1024)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._pending = 0
        self._chunks = 0
        self._written = 0
        self._last_flush_run: float | None = None
        self._last_flush_wall = wall()
        self.stopped: str | None = None
        self.messages = 0
        try:
            self._writer.start(profile="", library="viewpoint")
            self._writer.add_metadata("viewpoint", metadata)
            for name, data in attachments.items():
                self._writer.add_attachment(0, 0, name, "text/plain", data)
            self._sync()
        except BaseException:
            self._file.close()
            raise

    @property
    def open(self) -> bool:
        return self._file is not None

    @property
    def size(self) -> int:
        """Bytes in the file so far (the open chunk not counted)."""
        return self._written

    def write(self, topic: str, log_time_ns: int, data: bytes, sequence: int = 0) -> bool:
        """Add one message; False if it was not written (the sink is closed, or this stopped it)."""
        if self._file is None:
            return False
        try:
            channel = self._channel(topic)
            need = len(data) + MESSAGE_OVERHEAD
            if self._room() < need and self._pending:
                self._flush()  # compression may leave room: measure what the chunk really takes
            if self._room() < need:
                self.stop(f"size cap of {self.max_bytes / 1e6:g} MB reached")
                return False
            self._writer.add_message(channel, log_time_ns, data, log_time_ns, sequence)
            self._pending += need
            self.messages += 1
            return True
        except (OSError, ValueError) as exc:
            self.stop(f"write failed: {type(exc).__name__}: {exc}")
            return False

    def tick(self, run_time: float) -> None:
        """Close the open chunk if ``FLUSH_PERIOD_S`` has passed on the run clock or the wall clock since the last."""
        if self._file is None or not self._pending:
            return
        if self._last_flush_run is None:
            self._last_flush_run = run_time
        due = (run_time - self._last_flush_run >= FLUSH_PERIOD_S
               or self._wall() - self._last_flush_wall >= FLUSH_PERIOD_S)
        if due:
            try:
                self._flush()
            except (OSError, ValueError) as exc:
                self.stop(f"write failed: {type(exc).__name__}: {exc}")
                return
            self._last_flush_run = run_time

    def close(self) -> None:
        """Finish the file (summary and footer) and close it; idempotent."""
        if self._file is None:
            return
        file, self._file = self._file, None
        try:
            self._writer.finish()
            file.flush()
        except (OSError, ValueError) as exc:
            log.error("recording %s: could not finish the file (%s); it is readable up to its last chunk",
                      self.path, exc)
        finally:
            try:
                file.close()
            except OSError:
                pass

    # ---- internals

    def _room(self) -> int:
        reserve = SUMMARY_BASE + SUMMARY_PER_CHUNK * (self._chunks + 1)
        return self.max_bytes - self._written - self._pending - reserve

    def _channel(self, topic: str) -> int:
        channel = self._channels.get(topic)
        if channel is None:
            name = TOPICS[topic]
            schema = self._schemas.get(name)
            if schema is None:
                text = json.dumps(all_schemas()[name], separators=(",", ":")).encode("utf-8")
                schema = self._schemas[name] = self._writer.register_schema(name, "jsonschema", text)
            channel = self._channels[topic] = self._writer.register_channel(topic, "json", schema)
            self._pending += 256 + len(topic)
        return channel

    def _flush(self) -> None:
        assert self._file is not None
        self._writer.flush()
        self._chunks += 1
        self._pending = 0
        self._last_flush_wall = self._wall()
        self._written = self._file.tell()

    def _sync(self) -> None:
        assert self._file is not None
        self._file.flush()
        self._written = self._file.tell()

    def stop(self, reason: str) -> None:
        """Stop writing for ``reason``: finish the file and call ``on_stop`` once."""
        if self.stopped is not None:
            return
        self.stopped = reason
        self.close()
        self._on_stop(reason)
