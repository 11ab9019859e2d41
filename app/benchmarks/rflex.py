"""rFLEX benchmarks: decoder throughput (MB/s) and frame recovery under byte corruption.

Streams: 34-byte motion reports as the base sends them (escaped, §2.4.4), random bytes, and motion reports with
bit flips at 1e-3 and 1e-2 per byte. 8 MB per stream (1 MB with ``quick``), fed in 4 KiB chunks; the time is the
best of three runs. Recovery is the share of sent frames decoded intact; "false accepts" are corrupted frames that
passed framing and the XOR checksum.
"""

from __future__ import annotations

import random
import time

from drivers.rflex.framing import FrameDecoder
from drivers.rflex.protocol import MotionReport
from drivers.rflex.sim_base import FaultConfig, FaultInjector

CHUNK = 4096


def _reports(n: int, seed: int) -> list[bytes]:
    rng = random.Random(seed)
    return [MotionReport(axis=i % 2, position=rng.randrange(-2**31, 2**31), velocity=rng.randrange(-99999, 99999),
                         timestamp=i).encode(i & 0xFF, escape=True) for i in range(n)]


def _decode_mbps(stream: bytes, repeats: int) -> tuple[float, list]:
    best = float("inf")
    frames: list = []
    for _ in range(repeats):
        decoder = FrameDecoder()
        frames = []
        start = time.perf_counter()
        for i in range(0, len(stream), CHUNK):
            frames += decoder.feed(stream[i:i + CHUNK])
        best = min(best, time.perf_counter() - start)
    return len(stream) / best / 1e6, frames


def run(quick: bool = False) -> list[dict]:
    size = 1_000_000 if quick else 8_000_000
    repeats = 1 if quick else 3
    frames = _reports(size // 34, seed=1)
    results: list[dict] = []

    clean = b"".join(frames)
    mbps, decoded = _decode_mbps(clean, repeats)
    results.append({"name": "rflex decode, clean motion reports", "value": mbps, "unit": "MB/s",
                    "bytes": len(clean), "frames": len(decoded)})

    noise = random.Random(2).randbytes(size)
    mbps, decoded = _decode_mbps(noise, repeats)
    results.append({"name": "rflex decode, random bytes", "value": mbps, "unit": "MB/s",
                    "bytes": len(noise), "frames_accepted": len(decoded)})

    sent = set(frames)
    for rate in (1e-3, 1e-2):
        injector = FaultInjector(3)
        stream = b"".join(injector.apply(f, FaultConfig(corrupt_rate=rate)) for f in frames)
        mbps, decoded = _decode_mbps(stream, repeats)
        recovered = sum(f.raw in sent for f in decoded)
        results.append({"name": f"rflex decode, {rate:g} bit flips per byte", "value": mbps, "unit": "MB/s",
                        "bytes": len(stream)})
        results.append({"name": f"rflex frames recovered at {rate:g} flips per byte",
                        "value": 100.0 * recovered / len(frames), "unit": "%",
                        "frames_corrupted": injector.corrupted, "false_accepts": len(decoded) - recovered})
    return results
