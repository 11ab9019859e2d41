"""rFLEX framing: the §2.6 frames byte for byte, checksum, round-trips, resynchronisation, both receive families,
and a >1 MB fuzz stream that the decoder must survive without ever yielding a bad frame."""

from __future__ import annotations

import functools
import operator
import random
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.rflex_config import ATRV_MINI
from drivers.rflex.framing import MAX_FRAME_WIRE, START, VALID_PORTS, Family, Frame, FrameDecoder, checksum, encode
from drivers.rflex.protocol import brake, odometry, set_defaults, sonar, status_request

# §2.6: derived example frames, (builder, hex, port, ident, opcode, data hex).
SECTION_2_6 = [
    (lambda: brake(False), "1B 02 02 00 0C 00 0E 1B 03", 2, 0, 12, ""),
    (lambda: brake(True), "1B 02 02 00 0B 00 09 1B 03", 2, 0, 11, ""),
    (set_defaults, "1B 02 02 00 0A 00 08 1B 03", 2, 0, 10, ""),
    (status_request, "1B 02 01 00 01 00 00 1B 03", 1, 0, 1, ""),
    (lambda: odometry(True, ATRV_MINI), "1B 02 02 00 22 08 00 01 86 A0 00 00 00 03 0C 1B 03", 2, 0, 34,
     "00 01 86 A0 00 00 00 03"),
    (lambda: sonar(True, ATRV_MINI), "1B 02 04 04 00 0D 00 00 75 30 00 00 00 00 00 00 00 00 02 4A 1B 03", 4, 4, 0,
     "00 00 75 30 00 00 00 00 00 00 00 00 02"),
]


@pytest.mark.parametrize("build, wire, port, ident, opcode, data", SECTION_2_6)
def test_section_2_6_frames_encode_byte_for_byte(build, wire, port, ident, opcode, data) -> None:
    assert build() == bytes.fromhex(wire)
    assert encode(port, opcode, bytes.fromhex(data), ident) == bytes.fromhex(wire)


@pytest.mark.parametrize("family", list(Family))
@pytest.mark.parametrize("build, wire, port, ident, opcode, data", SECTION_2_6)
def test_section_2_6_frames_decode(build, wire, port, ident, opcode, data, family) -> None:
    (frame,) = FrameDecoder(family).feed(bytes.fromhex(wire))
    assert frame == Frame(port=port, opcode=opcode, data=bytes.fromhex(data), ident=ident)
    assert frame.raw == bytes.fromhex(wire)


def test_checksum_is_xor_from_port_to_end_of_data() -> None:
    assert checksum(b"") == 0
    assert checksum(b"\x02\x00\x0c\x00") == 0x0E
    body = bytes(range(256)) * 3
    expected = 0
    for b in body:
        expected ^= b
    assert checksum(body) == expected


frames_strategy = st.builds(
    Frame,
    port=st.integers(1, 6),
    opcode=st.integers(0, 255),
    data=st.binary(max_size=255),
    ident=st.integers(0, 255),
)
#: The wire bytes of such frames, escaped for an even ident and plain for an odd one (both families on one stream).
wire_frames = frames_strategy.map(lambda f: encode(f.port, f.opcode, f.data, f.ident, escape=f.ident % 2 == 0))


@settings(max_examples=300, deadline=None)
@given(frames=st.lists(frames_strategy, min_size=1, max_size=6), escape=st.booleans(),
       cuts=st.lists(st.integers(0, 2000), max_size=8))
def test_any_packets_round_trip_through_any_chunking(frames, escape, cuts) -> None:
    if not escape:  # the one ambiguous raw header, see test_auto_family_ambiguity_of_a_raw_ident_1b_opcode_0
        frames = [f for f in frames if (f.ident, f.opcode) != (0x1B, 0)] or [Frame(2, 10)]
    wire = b"".join(encode(f.port, f.opcode, f.data, f.ident, escape=escape) for f in frames)
    decoder = FrameDecoder(Family.AUTO)
    out = []
    previous = 0
    for cut in sorted(c % (len(wire) + 1) for c in cuts) + [len(wire)]:
        out += decoder.feed(wire[previous:cut])
        previous = cut
    assert out == frames
    assert decoder.stats.discarded_bytes == 0


@settings(max_examples=200, deadline=None)
@given(frame=frames_strategy)
def test_unescaped_frames_round_trip_in_length_family_and_escaped_in_escape_family(frame) -> None:
    plain = encode(frame.port, frame.opcode, frame.data, frame.ident)
    stuffed = encode(frame.port, frame.opcode, frame.data, frame.ident, escape=True)
    assert FrameDecoder(Family.LENGTH).feed(plain) == [frame]
    assert FrameDecoder(Family.ESCAPE).feed(stuffed) == [frame]


def _xor(data: bytes) -> int:
    return functools.reduce(operator.xor, data, 0)


def _assert_valid(frame: Frame) -> None:
    """Every yielded frame has good framing, a known port and a checksum that matches the wire bytes.

    Checked independently of the decoder: the raw bytes are re-read by hand per family.
    """
    raw, n = frame.raw, len(frame.data)
    assert raw[:2] == b"\x1b\x02" and raw[-2:] == b"\x1b\x03"
    assert frame.port in VALID_PORTS and n <= 255
    expected_body = bytes((frame.port, frame.ident, frame.opcode, n)) + frame.data
    if len(raw) == n + 9:  # unescaped (any escape makes a frame longer)
        body, wire_checksum = raw[2:-3], raw[-3]
    elif frame.port == 6 and len(raw) == n + 10 and raw[2:6] + raw[7:-3] == expected_body:  # ghost byte
        body, wire_checksum = raw[2:6] + raw[7:-3], raw[-3]
    else:
        unstuffed = bytearray()
        k = 2
        while k < len(raw) - 2:
            if raw[k] == 0x1B:
                assert raw[k + 1] in (0x00, 0x01)
                if raw[k + 1] == 0x00:
                    unstuffed.append(0x1B)
                k += 2
            else:
                unstuffed.append(raw[k])
                k += 1
        body, wire_checksum = bytes(unstuffed[:-1]), unstuffed[-1]
    assert body == expected_body
    assert wire_checksum == _xor(body) == frame.checksum


def _mutate(rng: random.Random, wire: bytes) -> bytes:
    """One of the damage kinds a serial line (or a confused base) produces."""
    kind = rng.randrange(6)
    b = bytearray(wire)
    if kind == 0:  # bit flips
        for _ in range(rng.randint(1, 3)):
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
    elif kind == 1:  # truncation
        del b[rng.randrange(1, len(b)):]
    elif kind == 2:  # insertion of random bytes
        i = rng.randrange(len(b) + 1)
        b[i:i] = rng.randbytes(rng.randint(1, 4))
    elif kind == 3:  # duplicated ESC bytes
        for i in reversed([i for i, x in enumerate(b) if x == 0x1B]):
            if rng.random() < 0.5:
                b.insert(i, 0x1B)
    elif kind == 4:  # stray escape codes (1B 00 / 1B 01 / 1B 02) injected
        i = rng.randrange(2, len(b) + 1)
        b[i:i] = bytes((0x1B, rng.choice((0, 1, 2, 3))))
    else:  # a deletion
        del b[rng.randrange(len(b))]
    return bytes(b)


def test_fuzz_more_than_a_megabyte_never_raises_and_never_yields_a_bad_frame() -> None:
    rng = random.Random(20240611)
    sent: list[Frame] = []
    chunks: list[bytes] = []
    size = 0
    while size < 1_300_000:
        choice = rng.random()
        if choice < 0.25:  # pure random garbage, sometimes heavy on ESC/STX/ETX
            junk = rng.randbytes(rng.randint(1, 600)) if rng.random() < 0.7 else bytes(
                rng.choice((0x1B, 0x02, 0x03, 0x00, 0x01, rng.randrange(256))) for _ in range(rng.randint(1, 60)))
            chunks.append(junk)
        else:
            frame = Frame(port=rng.randint(1, 6), opcode=rng.randrange(256),
                          data=bytes(rng.choice((0x1B, rng.randrange(256))) for _ in range(rng.choice((0, 8, 14, 25,
                                                                                                   rng.randrange(256))))),
                          ident=rng.randrange(256))
            wire = encode(frame.port, frame.opcode, frame.data, frame.ident, escape=rng.random() < 0.5)
            if choice < 0.6:
                chunks.append(wire)
                sent.append(frame)
            else:
                chunks.append(_mutate(rng, wire))
        size += len(chunks[-1])
    stream = b"".join(chunks)
    assert len(stream) >= 1_000_000

    decoder = FrameDecoder(Family.AUTO)
    started = time.process_time()
    got: list[Frame] = []
    i = 0
    while i < len(stream):
        n = rng.randint(1, 4096)
        got += decoder.feed(stream[i:i + n])
        i += n
    elapsed = time.process_time() - started
    for frame in got:
        _assert_valid(frame)

    # Intact frames come out in order; the ones in between are mutated frames whose damage happened to keep the
    # framing and the XOR valid (e.g. two flips of the same bit, or an inserted 1B 01, which the ESC family drops).
    remaining = iter(got)
    recovered = sum(any(frame == g for g in remaining) for frame in sent)
    assert recovered >= 0.99 * len(sent), (recovered, len(sent))
    print(f"\nfuzz: {len(stream) / 1e6:.2f} MB in {elapsed:.2f} s; intact frames {len(sent)}, recovered {recovered}; "
          f"{len(got) - recovered} more frames passed the checks; {decoder.stats.rejected} candidates rejected")


def test_garbage_before_and_between_frames_is_skipped() -> None:
    a = encode(2, 33, bytes(25), 7)
    b = encode(1, 1, bytes(9), 8, escape=True)
    tail = [encode(2, 33, bytes(25), 10 + i) for i in range(5)]
    # "1B 02 03 g a r": a plausible start (port 3) whose LEN 'r' = 114 swallows both frames until it is disproved.
    stream = b"\x00\xff\x1b\x1b\x02\x03garbage" + a + b"\x1b\x02\x99\x1b" + b + b"\x1b" + b"".join(tail)
    frames = FrameDecoder().feed(stream)
    assert [(f.port, f.ident) for f in frames] == [(2, 7), (1, 8)] + [(2, 10 + i) for i in range(5)]


def test_frame_cut_in_half_across_reads() -> None:
    wire = encode(2, 33, bytes(range(25)), 3)
    for cut in range(len(wire)):
        decoder = FrameDecoder()
        assert decoder.feed(wire[:cut]) == []
        assert [f.data for f in decoder.feed(wire[cut:])] == [bytes(range(25))]


def test_a_fake_start_with_a_huge_len_does_not_lose_the_frames_behind_it() -> None:
    real = [encode(2, 33, bytes(25), i) for i in range(10)]
    stream = b"\x1b\x02\x02\x00\x21\xff" + b"".join(real)  # claims 255 data bytes
    decoder = FrameDecoder()
    frames = []
    for i in range(0, len(stream), 5):
        frames += decoder.feed(stream[i:i + 5])
    assert [f.ident for f in frames] == list(range(10))


def test_bad_checksum_is_dropped_and_decoding_resumes() -> None:
    good = encode(2, 11, b"")
    bad = bytearray(encode(2, 12, b""))
    bad[6] ^= 0x01
    assert FrameDecoder().feed(bytes(bad) + good) == [Frame(2, 11)]


def test_escape_family_unescapes_1b00_and_drops_1b01() -> None:
    data = b"\x01\x1b\x02"
    body = bytes((2, 0, 33, len(data))) + data
    cs = checksum(body)
    wire = b"\x1b\x02" + b"\x02\x00\x21\x03" + b"\x01\x1b\x00\x02" + b"\x1b\x01" + bytes((cs,)) + b"\x1b\x03"
    for family in (Family.ESCAPE, Family.AUTO):
        (frame,) = FrameDecoder(family).feed(wire)
        assert frame.data == data
    assert FrameDecoder(Family.LENGTH).feed(wire) == []  # a length-only parser rejects it (§6.1)


def test_escape_family_rejects_unknown_escape_and_length_family_rescues_raw_1b_03_in_data() -> None:
    data = b"\x1b\x03\x1b\x05"  # raw, unescaped: an ESC parser would stop early or lose bytes
    wire = encode(2, 33, data)
    assert FrameDecoder(Family.ESCAPE).feed(wire) == []
    assert [f.data for f in FrameDecoder(Family.AUTO).feed(wire)] == [data]


def test_checksum_byte_0x1b_unescaped_is_read_by_length_family() -> None:
    # §2.4.5: an ESC-scanning parser mis-frames a packet whose checksum is 1B; the length-driven one does not.
    data = bytes((0x1B ^ 2 ^ 0 ^ 1 ^ 1,))
    wire = encode(2, 1, data)
    assert wire[-3] == 0x1B
    assert FrameDecoder(Family.ESCAPE).feed(wire) == []
    assert [f.data for f in FrameDecoder(Family.AUTO).feed(wire)] == [data]


def test_ir_ghost_byte_is_removed() -> None:
    # §2.4.3: a port-6 frame one byte too long, still ending 1B 03, has a ghost byte at offset 6.
    wire = encode(6, 1, b"\x01\x02\x03")
    haunted = wire[:6] + b"\x55" + wire[6:]
    (frame,) = FrameDecoder(Family.LENGTH).feed(haunted)
    assert frame == Frame(6, 1, b"\x01\x02\x03")
    assert frame.raw == haunted
    # Only port 6 is haunted.
    other = encode(2, 1, b"\x01\x02\x03")
    assert FrameDecoder(Family.LENGTH).feed(other[:6] + b"\x55" + other[6:]) == []


def test_unknown_ports_are_rejected() -> None:
    assert FrameDecoder().feed(encode(0, 1, b"")) == []
    assert FrameDecoder().feed(encode(9, 1, b"")) == []


def test_encode_rejects_oversized_data() -> None:
    with pytest.raises(ValueError):
        encode(2, 1, bytes(256))


@settings(max_examples=300, deadline=None)
@given(pieces=st.lists(st.one_of(st.binary(max_size=40),
                                 st.sampled_from([b"\x1b", b"\x1b\x02", b"\x1b\x03", b"\x1b\x00", b"\x1b\x01"]),
                                 wire_frames),
                       max_size=30),
       family=st.sampled_from(list(Family)))
def test_arbitrary_streams_never_raise_and_only_yield_valid_frames(pieces, family) -> None:
    decoder = FrameDecoder(family)
    for piece in pieces:
        for frame in decoder.feed(piece):
            _assert_valid(frame)
    assert decoder.stats.bytes_in == sum(map(len, pieces))


def test_auto_family_ambiguity_of_a_raw_ident_1b_opcode_0() -> None:
    # XOR ignores the 00 of 1B 00, so an unescaped header "ident 1B, opcode 00, LEN n" with data[0] = n - 1 also
    # reads as an escaped frame. AUTO prefers the escaped reading (the base escapes; hosts send ident 0 or 4);
    # the length family reads it as sent.
    frame = Frame(port=2, opcode=0, data=bytes((2, 7, 9)), ident=0x1B)
    raw = encode(frame.port, frame.opcode, frame.data, frame.ident)
    assert FrameDecoder(Family.LENGTH).feed(raw) == [frame]
    assert FrameDecoder(Family.AUTO).feed(raw) == [Frame(port=2, opcode=3, data=bytes((7, 9)), ident=0x1B)]
    escaped = encode(2, 4, b"\x00\x00\x00", 0x1B, escape=True)  # reads both ways at the same end
    assert FrameDecoder(Family.AUTO).feed(escaped) == [Frame(2, 4, b"\x00\x00\x00", 0x1B)]


FILLER = b"\x1b\x01"


@pytest.mark.parametrize("chunk_size", [1, 7, 4096])
def test_endless_fillers_after_a_start_stay_bounded_and_linear(chunk_size: int) -> None:
    """``1B 02`` then ``1B 01`` fillers (dropped by the ESC family) used to grow the buffer without limit and take
    quadratic time (128 KB took 35 s). Now the candidate dies after one maximal frame, and a frame behind it is
    still found."""
    total = 3_000_000 if chunk_size > 1 else 200_000  # byte-at-a-time feeding costs a Python call per byte
    stream = (START + FILLER * (total // 2))[:total]
    tail = encode(2, 33, bytes(25), 5)
    decoder = FrameDecoder(Family.AUTO)
    started = time.process_time()
    largest = 0
    for i in range(0, len(stream), chunk_size):
        assert decoder.feed(stream[i:i + chunk_size]) == []
        largest = max(largest, decoder.buffered)
    assert decoder.feed(tail) == [Frame(2, 33, bytes(25), 5)]
    elapsed = time.process_time() - started
    assert largest < MAX_FRAME_WIRE
    # CPU time, here and below: the bounds catch quadratic time, and a loaded machine stretches wall time several-fold.
    assert elapsed < 10.0, elapsed  # measured about 0.01 s (4096-byte chunks) and 0.15 s (bytes); was hours
    print(f"\nfillers: {len(stream) / 1e6:.1f} MB in {chunk_size}-byte chunks, {elapsed:.3f} s, "
          f"largest buffer {largest} bytes")


def test_many_restarts_among_fillers_are_linear() -> None:
    """Starts every 602 bytes, each followed by fillers: every candidate is read to the next start, no further."""
    piece = START + FILLER * 300
    stream = piece * 6000  # 3.6 MB
    decoder = FrameDecoder()
    started = time.process_time()
    for i in range(0, len(stream), 4096):
        assert decoder.feed(stream[i:i + 4096]) == []
        assert decoder.buffered < MAX_FRAME_WIRE
    elapsed = time.process_time() - started
    assert elapsed < 15.0, elapsed
    assert decoder.stats.rejected >= 6000 - 1


def test_a_waiting_candidate_is_not_rescanned_on_every_byte() -> None:
    """Starts just under one maximal frame apart, fed a byte at a time (a fast reader on a slow line): each feed
    resumes the waiting candidate's scan, so the cost per byte stays constant (it was ~260 ESC steps per byte,
    14 KB/s, about the line rate itself)."""
    piece = START + FILLER * 259
    stream = piece * 200  # 104 KB
    decoder = FrameDecoder()
    started = time.process_time()
    for i in range(len(stream)):
        assert decoder.feed(stream[i:i + 1]) == []
    elapsed = time.process_time() - started
    assert decoder.stats.rejected == 199
    assert elapsed < 3.0, elapsed  # measured 0.3 s; 7.5 s before the scan was resumed
    print(f"\nbyte-at-a-time starts among fillers: {len(stream) / elapsed / 1e3:.0f} KB/s")


def test_the_longest_frames_still_decode() -> None:
    """Every body byte a 1B (escaped to 1B 00), and a short frame padded with fillers up to the bound."""
    longest = encode(2, 33, b"\x1b" * 255, 0x1B, escape=True)
    assert len(longest) <= MAX_FRAME_WIRE
    assert FrameDecoder(Family.ESCAPE).feed(longest) == [Frame(2, 33, b"\x1b" * 255, 0x1B)]
    short = encode(2, 11, b"", escape=True)
    padding = (MAX_FRAME_WIRE - len(short)) // 2
    padded = short[:6] + FILLER * padding + short[6:]
    assert len(padded) <= MAX_FRAME_WIRE
    assert FrameDecoder(Family.ESCAPE).feed(padded) == [Frame(2, 11)]
    too_long = short[:6] + FILLER * (padding + 1) + short[6:]
    assert FrameDecoder(Family.ESCAPE).feed(too_long) == []


@settings(max_examples=200, deadline=None)
@given(pieces=st.lists(st.one_of(st.binary(max_size=40), st.just(START), st.just(FILLER * 50),
                                 st.sampled_from([b"\x1b", b"\x1b\x03", b"\x1b\x00"]),
                                 wire_frames),
                       max_size=40),
       family=st.sampled_from(list(Family)))
def test_streams_with_fillers_keep_the_buffer_bounded_and_yield_only_valid_frames(pieces, family) -> None:
    decoder = FrameDecoder(family)
    for piece in pieces:
        for frame in decoder.feed(piece):
            _assert_valid(frame)
        assert decoder.buffered < MAX_FRAME_WIRE
