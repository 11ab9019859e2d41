"""rFLEX packet framing: encoding, the XOR checksum and an incremental, resynchronising decoder.

Wire layout (fact sheet §2.1): ``1B 02 PORT ID OPCODE LEN DATA[LEN] CHECKSUM 1B 03``, LEN + 9 bytes in all, with the
checksum the XOR of PORT through the last DATA byte (§2.2). No source stuffs bytes on transmit (§2.4.1), but the
base is believed to escape a literal ``0x1B`` in its output as ``1B 00`` (§2.4.3-4), so the decoder understands both
receive families at once: the length-driven one (P/C) and the ESC state machine (R/V/U/F).

The 8-bit XOR is weak: it misses an even number of flips of the same bit, and it ignores the 00 that ``1B 00``
inserts, so one unescaped header (ident 1B, opcode 00) also reads as an escaped frame; :class:`Family` LENGTH or
ESCAPE removes that ambiguity when the stream's family is known.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Final

ESC = 0x1B
STX = 0x02
ETX = 0x03
START = bytes((ESC, STX))
END = bytes((ESC, ETX))
OVERHEAD = 9  # §2.1: ESC STX PORT ID OPCODE LEN ... CHECKSUM ESC ETX
MAX_DATA = 255  # LEN is one byte
# §3: ports 1 (SYS) to 6 (IR). A candidate frame naming any other port is garbage, which cuts the false accepts the
# weak 8-bit checksum would let through by a factor of about 40.
VALID_PORTS = frozenset(range(1, 7))
IR_PORT = 6  # §2.4.3: the only port with the "ghost byte" quirk
_MAX_BODY = 4 + MAX_DATA + 1  # PORT ID OPCODE LEN, data, checksum: the part between the start and end markers
#: The longest frame either family can accept (bytes on the wire): every body byte escaped as ``1B 00``. The ESC
#: family drops ``1B 01`` fillers, so without this bound a start followed by endless fillers stays a candidate
#: forever; with it the decoder never buffers more than one maximal frame.
MAX_FRAME_WIRE = len(START) + 2 * _MAX_BODY + len(END)


def checksum(body: bytes | bytearray | memoryview) -> int:
    """XOR of ``body`` (PORT through the last DATA byte, §2.2); 0 for an empty range."""
    # int.from_bytes keeps this in C: XOR-folding the bytes of a big integer is the XOR of the bytes.
    acc = int.from_bytes(body, "little")
    x = 0
    while acc:
        x ^= acc & 0xFFFFFFFFFFFFFFFF
        acc >>= 64
    x ^= x >> 32
    x ^= x >> 16
    x ^= x >> 8
    return x & 0xFF


@dataclass(frozen=True, slots=True)
class Frame:
    """One decoded packet. ``raw`` is the exact wire bytes it was decoded from (not part of equality)."""

    port: int
    opcode: int
    data: bytes = b""
    ident: int = 0
    raw: bytes = field(default=b"", compare=False, repr=False)

    @property
    def checksum(self) -> int:
        """The checksum this frame carries (§2.2)."""
        return checksum(bytes((self.port, self.ident, self.opcode, len(self.data))) + self.data)


def encode(port: int, opcode: int, data: bytes = b"", ident: int = 0, *, escape: bool = False) -> bytes:
    """The wire bytes of one packet.

    Hosts send verbatim (§2.4.1), which is the default. ``escape=True`` writes every ``0x1B`` between the start and
    end markers as ``1B 00``, the form the base is believed to emit (§2.4.4); the simulated base uses it.
    """
    if not 0 <= port <= 255 or not 0 <= opcode <= 255 or not 0 <= ident <= 255:
        raise ValueError(f"port/opcode/ident must be bytes, got {port}/{opcode}/{ident}")
    if len(data) > MAX_DATA:
        raise ValueError(f"rFLEX DATA is at most {MAX_DATA} bytes, got {len(data)}")
    body = bytes((port, ident, opcode, len(data))) + bytes(data)
    body += bytes((checksum(body),))
    if escape:
        body = body.replace(b"\x1b", b"\x1b\x00")
    return START + body + END


class Family(Enum):
    """Which receive rules the decoder applies (§2.4.3)."""

    LENGTH = "length"  # P/C: LEN + 9 bytes, then 1B 03 at the computed end; no un-stuffing
    ESCAPE = "escape"  # R/V/U/F: 1B 00 -> 1B, 1B 01 dropped, 1B 03 ends the frame
    AUTO = "auto"  # both: whichever yields a well-formed frame with a good checksum


@dataclass(slots=True)
class DecoderStats:
    """Running counters of a decoder: bytes fed, frames yielded, bytes in yielded frames, rejected candidates."""

    bytes_in: int = 0
    frames: int = 0
    frame_bytes: int = 0
    rejected: int = 0

    @property
    def discarded_bytes(self) -> int:
        """Bytes that were not part of a yielded frame (including any still buffered)."""
        return self.bytes_in - self.frame_bytes


class _Outcome(Enum):
    """Trying one family at one candidate start found no frame: it may still come (WAIT), or cannot (FAIL)."""

    WAIT = "wait"
    FAIL = "fail"


_WAIT: Final = _Outcome.WAIT
_FAIL: Final = _Outcome.FAIL
#: What trying one family gives: a frame and the index just past it, or an outcome without a frame.
_Attempt = tuple[Frame, int] | _Outcome


class FrameDecoder:
    """Incremental decoder: feed it byte chunks as they arrive, it returns the complete, valid frames.

    It hunts for ``1B 02``, accepts a candidate only if its framing is well formed, the port is known (§3) and the
    checksum matches (§2.2), and otherwise resumes the hunt one byte after the rejected start (§2.5), so garbage
    before, inside or between frames costs at most the frames it touches. It never raises on input, and between
    calls it buffers less than one maximal frame (:data:`MAX_FRAME_WIRE`): a candidate that has not ended within
    that many bytes is rejected. Each candidate is read at most that far, and a candidate still waiting for bytes
    resumes its ESC scan where the last call left it, so decoding is linear in the input however it is chunked.
    """

    def __init__(self, family: Family = Family.AUTO) -> None:
        self.family = family
        self.stats = DecoderStats()
        self._buf = bytearray()
        # The ESC reading of the candidate that waits at the buffer's head: (start, resume index, decoded so far).
        self._scan: tuple[int, int, bytearray] | None = None

    @property
    def buffered(self) -> int:
        """Bytes held back for a frame not yet complete (always < :data:`MAX_FRAME_WIRE` between calls)."""
        return len(self._buf)

    def reset(self) -> None:
        """Forget any partial frame (e.g. after the port is reopened); its bytes count as discarded."""
        self._buf.clear()
        self._scan = None

    def feed(self, chunk: bytes | bytearray | memoryview) -> list[Frame]:
        """Append ``chunk`` and return every frame it completes, in stream order."""
        buf = self._buf
        buf += chunk
        self.stats.bytes_in += len(chunk)
        out: list[Frame] = []
        i = 0
        while True:
            j = buf.find(START, i)
            if j < 0:
                # A trailing ESC may be the first half of the next start marker.
                i = len(buf) - 1 if buf and buf[-1] == ESC else len(buf)
                break
            result = self._try(buf, j)
            if result is _WAIT:
                i = j
                break
            self._scan = None
            if result is _FAIL:
                self.stats.rejected += 1
                i = j + 1
                continue
            frame, end = result
            out.append(frame)
            self.stats.frames += 1
            self.stats.frame_bytes += end - j
            i = end
        # Only a waiting candidate's scan survives, moved with the bytes before it that are dropped now.
        scan = self._scan
        self._scan = (0, scan[1] - i, scan[2]) if scan is not None and scan[0] == i else None
        del buf[:i]
        return out

    def _try(self, buf: bytearray, j: int) -> _Attempt:
        """Decode a frame starting at ``buf[j]`` (a ``1B 02``): (Frame, end index), _WAIT or _FAIL."""
        by_escape = self._try_escape(buf, j) if self.family is not Family.LENGTH else _FAIL
        if isinstance(by_escape, tuple) and j + buf[j + 5] + OVERHEAD >= by_escape[1]:  # a frame, not _WAIT/_FAIL
            return by_escape  # the length reading could not end sooner, so it could not win (see below)
        by_length = self._try_length(buf, j) if self.family is not Family.ESCAPE else _FAIL
        found = [r for r in (by_escape, by_length) if r is not _WAIT and r is not _FAIL]
        if found:
            # Both readings can pass by coincidence: XOR ignores the 00 that 1B 00 inserts, so an escaped ident 1B
            # can also read as a frame with a shifted header. Take the one that ends first (a wrong short frame
            # costs one frame, a wrong long one swallows the frames after it); on a tie, the escaped reading, as
            # the base is believed to escape (§2.4.4) and hosts never send ident 1B. No wait is needed: a
            # reading still waiting for bytes would end later anyway.
            return min(found, key=lambda r: r[1])
        return _WAIT if _WAIT in (by_length, by_escape) else _FAIL

    @staticmethod
    def _try_length(buf: bytearray, j: int) -> _Attempt:
        """§2.4.3 length-driven: LEN + 9 bytes, ``1B 03`` at the computed end, plus P's port-6 ghost byte."""
        have = len(buf) - j
        if have < 6:
            return _WAIT
        n = buf[j + 5]
        total = n + OVERHEAD
        if have < total:
            return _WAIT
        port = buf[j + 2]
        if port not in VALID_PORTS:
            return _FAIL
        if buf[j + total - 2] == ESC and buf[j + total - 1] == ETX:
            body = buf[j + 2 : j + 6 + n]
            if checksum(body) == buf[j + 6 + n]:
                return _frame(body, bytes(buf[j : j + total])), j + total
        if port != IR_PORT:
            return _FAIL
        # §2.4.3: an IR frame exactly one byte too long that still ends 1B 03 carries a "ghost byte" at offset 6.
        if have < total + 1:
            return _WAIT
        if buf[j + total - 1] != ESC or buf[j + total] != ETX:
            return _FAIL
        body = buf[j + 2 : j + 6] + buf[j + 7 : j + 7 + n]
        if checksum(body) != buf[j + 7 + n]:
            return _FAIL
        return _frame(body, bytes(buf[j : j + total + 1])), j + total + 1

    def _try_escape(self, buf: bytearray, j: int) -> _Attempt:
        """§2.4.3 ESC state machine: ``1B 00`` -> ``1B``, ``1B 01`` dropped, ``1B 03`` ends; anything else fails.

        The frame must end within :data:`MAX_FRAME_WIRE` bytes of its start, fillers included. A wait leaves the
        scan in ``_scan``; the next call for the same start resumes it instead of reading the bytes again.
        """
        if self._scan is not None and self._scan[0] == j:
            _, k, decoded = self._scan
        else:
            k, decoded = j + 2, bytearray()
        self._scan = None
        end_of_buf = len(buf)
        limit = j + MAX_FRAME_WIRE  # the end marker's last byte lies before this index
        while True:
            e = buf.find(ESC, k, limit)
            if e < 0:
                decoded += buf[k:min(end_of_buf, limit)]
                if len(decoded) > _MAX_BODY or end_of_buf >= limit:
                    return _FAIL
                self._scan = (j, end_of_buf, decoded)
                return _WAIT
            decoded += buf[k:e]
            if len(decoded) > _MAX_BODY or e + 1 >= limit:
                return _FAIL
            if e + 1 >= end_of_buf:
                self._scan = (j, e, decoded)  # resume at the ESC, once the byte after it is in
                return _WAIT
            code = buf[e + 1]
            k = e + 2
            if code == 0x00:
                decoded.append(ESC)
            elif code == 0x01:
                continue
            elif code == ETX:
                break
            else:
                # R loses the byte after an unknown escape; a frame that lost a byte cannot be trusted, and
                # 1B 02 here is the start of the next frame.
                return _FAIL
        if len(decoded) < 5 or decoded[3] != len(decoded) - 5 or decoded[0] not in VALID_PORTS:
            return _FAIL
        if checksum(decoded[:-1]) != decoded[-1]:
            return _FAIL
        return _frame(decoded[:-1], bytes(buf[j:k])), k


def _frame(body: bytes | bytearray, raw: bytes) -> Frame:
    """A Frame from the checked PORT..DATA body."""
    return Frame(port=body[0], ident=body[1], opcode=body[2], data=bytes(body[4:]), raw=raw)
