"""Per-call cost of the codec against cantools with library defaults.

    python -m tools.benchmark.codec_speed [--frames 20000] [--repeat 7]

The reference is the naive echo node: ``db.decode_message(id, data)`` for WheelSpeed
and ``db.encode_message(id, signals)`` for BrakeCmd, defaults everywhere (strict encode,
choice strings on decode) and no E2E at all. Ours includes the E2E CRC and, for
``Receiver.receive``, the counter check. Numbers are the best of ``--repeat`` runs over
``--frames`` distinct frames, in microseconds per call, loop overhead included on both
sides alike.
"""

from __future__ import annotations

import argparse
import random
import time
from collections.abc import Callable, Sequence
from typing import Any

from dbc.codec import get_codec
from dbc.database import load_database
from dbc.e2e import reference_crc
from dbc.messages import BrakeCmd, EcuMode, FaultFlag, SensorStatus, WheelSpeed


def _best_us(fn: Callable[[Sequence[Any]], None], items: Sequence[Any], repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn(items)
        best = min(best, time.perf_counter() - t0)
    return best / len(items) * 1e6


def run(frames: int = 20000, repeat: int = 7, seed: int = 1) -> dict[str, float]:
    """Measure; returns {case: microseconds per call}."""
    rng = random.Random(seed)
    db, codec = load_database(), get_codec()
    ws_id = codec.spec(WheelSpeed).frame_id
    bc_id = codec.spec(BrakeCmd).frame_id
    wheel = [
        WheelSpeed(k & 15, SensorStatus.OK, k & 0xFFFF, rng.uniform(0, 300), rng.uniform(0, 3000))
        for k in range(frames)
    ]
    cmds = [
        BrakeCmd(k & 15, EcuMode.ABS_ACTIVE, k & 0xFFFF, rng.uniform(0, 3000), FaultFlag.NONE)
        for k in range(frames)
    ]
    ws_data = [codec.encode(f)[1] for f in wheel]
    cmd_dicts = [
        {
            "BrakeCmd_CRC": 0,
            "BrakeCmd_Counter": c.counter,
            "EcuMode": int(c.ecu_mode),
            "BrakeCmd_Seq": c.seq,
            "BrakeTorqueReq": c.brake_torque_req,
            "EcuFaultFlags": 0,
        }
        for c in cmds
    ]
    results: dict[str, float] = {}

    def cantools_decode(items: Sequence[bytes]) -> None:
        decode = db.decode_message
        for d in items:
            decode(ws_id, d)

    def cantools_encode(items: Sequence[dict[str, Any]]) -> None:
        encode = db.encode_message
        for s in items:
            encode(bc_id, s)

    def cantools_encode_e2e(items: Sequence[dict[str, Any]]) -> None:
        encode = db.encode_message
        for s in items:
            d = bytearray(encode(bc_id, s))
            d[0] = reference_crc(d, 0x30 + (d[1] & 15))

    def ours_receive(items: Sequence[bytes]) -> None:
        receive = codec.receiver(accept=(WheelSpeed,)).receive
        for d in items:
            receive(ws_id, d)

    def ours_decode(items: Sequence[bytes]) -> None:
        decode = codec.decode
        for d in items:
            decode(ws_id, d)

    def ours_encode(items: Sequence[BrakeCmd]) -> None:
        encode = codec.encode
        for f in items:
            encode(f)

    results["cantools decode_message (WheelSpeed, no E2E)"] = _best_us(cantools_decode, ws_data, repeat)
    results["ours Receiver.receive (WheelSpeed, CRC + counter)"] = _best_us(ours_receive, ws_data, repeat)
    results["ours Codec.decode (WheelSpeed, CRC, stateless)"] = _best_us(ours_decode, ws_data, repeat)
    results["cantools encode_message (BrakeCmd, strict, no E2E)"] = _best_us(cantools_encode, cmd_dicts, repeat)
    results["cantools encode_message + cantools CRC (BrakeCmd)"] = _best_us(cantools_encode_e2e, cmd_dicts, repeat)
    results["ours Codec.encode (BrakeCmd, with CRC)"] = _best_us(ours_encode, cmds, repeat)
    results["echo: cantools decode + encode"] = (
        results["cantools decode_message (WheelSpeed, no E2E)"]
        + results["cantools encode_message (BrakeCmd, strict, no E2E)"]
    )
    results["echo: ours receive + encode"] = (
        results["ours Receiver.receive (WheelSpeed, CRC + counter)"]
        + results["ours Codec.encode (BrakeCmd, with CRC)"]
    )
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20000)
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args(argv)
    for name, us in run(args.frames, args.repeat).items():
        print(f"{us:8.2f} us  {name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
