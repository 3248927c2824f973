"""The ECU node's I/O shell over a ``can.BusABC`` (``EcuNode``); ``ecu.node`` is its process.

The node blocks in its bus's receive (``dbc.rawcan.FrameIO``: the raw socket on
socketcan, python-can elsewhere) and handles each frame as it arrives (no polling
sleep): a ``VehicleSpeedRef`` is kept for the WheelSpeed of the same period; a
``WheelSpeed`` runs one pure ``EcuCore.step`` and is answered at once by one
``BrakeCmd`` with the same sequence number; every 10th period adds ``EcuStatus`` and
``EcuDiag``. Frames are checked by the bus contract (DLC, E2E CRC and alive counter,
ranges); rejected ones are counted per reason and never used. In real time a period
whose answer takes longer than the period (frame read to BrakeCmd sent) counts as late.

Fallback (documented in the README's fault table): no valid WheelSpeed for
``wheel_speed_timeout_periods`` (10 ms by default; not in lockstep, where the bench's
START said that time is the frames' sequence) puts the ECU in FALLBACK: it stops
modulating, resets the E2E counter reference, and answers the next frames in mode
FALLBACK with the driver's demand (conventional braking) until ``recovery_periods`` good
frames in a row have come; then it re-initialises its observer and controller from the
fresh measurements and modulates again.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from pathlib import Path
from typing import Any

import can

import dbc
from dbc.rawcan import ERROR, EXTENDED, REMOTE, FrameIO, Received, flags_of

from .config import EcuConfig
from .core import EcuInput, EcuMode, EcuOutput, EcuState
from .diagnostics import FaultMemory, Plausibility
from .observer import internals

STATUS_EVERY = 10  # EcuStatus and EcuDiag every 10 periods (10 ms at 1 ms)
REF_SLOTS = 16  # VehicleSpeedRef frames kept, by seq
_BUS_MODE = {m: dbc.EcuMode(int(m)) for m in EcuMode}  # the core's modes as the DBC's (no enum call per frame)

RECORD_COLUMNS = (
    "seq", "t_s", "omega_w_meas_radps", "v_ref_mps", "brake_demand_nm", "brake_torque_cmd_nm", "slip_target",
    "s", "slip_est", "v_est_mps", "omega_v_est_radps", "k_gain", "saturated", "mode", "omega_w_est_radps", "P11", "P12", "P22",
    "mu_p_est", "handle_us",
)  # fmt: skip

_REASON_FLAG = {
    dbc.Rejection.BAD_CRC: dbc.FaultFlag.BAD_CRC,
    dbc.Rejection.REPEATED_COUNTER: dbc.FaultFlag.BAD_COUNTER,
    dbc.Rejection.SKIPPED_COUNTER: dbc.FaultFlag.BAD_COUNTER,
    dbc.Rejection.WRONG_DLC: dbc.FaultFlag.BAD_DLC,
}


class EcuNode:
    """The ECU on a bus: ``run`` handles frames until BenchControl STOP or a signal."""

    def __init__(self, cfg: EcuConfig, bus: can.BusABC, *, exit_on_stop: bool = True) -> None:
        self.cfg, self.bus = cfg, bus
        self.io = FrameIO(bus)  # on socketcan, the bus's raw socket (dbc/rawcan.py)
        self.core = cfg.core
        self.r_w = cfg.core.p.r_w
        self.codec = dbc.get_codec()
        self.rx = self.codec.receiver(accept=(dbc.WheelSpeed, dbc.VehicleSpeedRef, dbc.BenchControl))
        self.timeout_s = cfg.wheel_speed_timeout_periods * cfg.period_s
        self.exit_on_stop = exit_on_stop
        # In lockstep (BenchControl START, mode LOCKSTEP) time is the frames' sequence, not
        # the wall clock: a slow bus is no fault, so the wall-clock timeout is off.
        self.lockstep = False
        self.state: EcuState | None = None
        # The last 16 references by seq mod 16: a late WheelSpeed still finds its period's.
        self.refs: list[dbc.VehicleSpeedRef | None] = [None] * REF_SLOTS
        self.rejections: Counter[str] = Counter()
        self.rejected_total = 0
        self.timeouts = 0
        self.fault_flags = dbc.FaultFlag.NONE
        self.fallback = False
        self.good_in_row = 0
        self._seq_last_raw: int | None = None
        self._seq_abs = 0  # the sequence unwrapped: t = seq_abs * T
        self._t_last = 0.0
        self.memory = FaultMemory()
        veh = cfg.core.controller.p
        # The wheel's largest possible acceleration: all the brake plus the best road.
        a_max = (veh.T_max + veh.b2N.hi / veh.b3.lo * veh.mu_p_max) * veh.b3.hi
        self.plausibility = Plausibility(a_max, cfg.period_s)
        self.error_frames = 0
        self.last_out: EcuOutput | None = None
        self.handled = 0
        # Real time: periods whose answer took longer than the period itself to go out
        # (from reading the WheelSpeed to sending the BrakeCmd, and its record written).
        self.late_periods = 0
        self._period_us = cfg.period_s * 1e6
        self.tx_counter = 0  # BrakeCmd's own alive counter (E2E P2: one step per frame sent)
        self.recorder: dbc.RowRecorder | None = None
        self.rows: list[tuple[float, ...]] = []  # kept in memory when there is no recorder (tests)
        self.stop_requested = False

    # -- frames -----------------------------------------------------------------------------

    def _send(self, frame: Any) -> None:
        frame_id, data = self.codec.encode(frame)
        self.io.send(frame_id, data)

    def _t(self, seq: int) -> float:
        """The period's time from its sequence number, unwrapped across 65535 -> 0 (a
        restarted ECU joins a running stop at the right time)."""
        if self._seq_last_raw is not None:
            d = (seq - self._seq_last_raw) & 0xFFFF
            self._seq_abs += d - 65536 if d > 32768 else d
        else:
            self._seq_abs = seq
        self._seq_last_raw = seq
        return self._seq_abs * self.cfg.period_s

    def _reject(self, r: dbc.Rejected) -> None:
        self.rejections[r.reason.name] += 1
        self.rejected_total += 1
        self.fault_flags |= _REASON_FLAG.get(r.reason, dbc.FaultFlag.NONE)
        self.memory.report(r.reason.name, self._t_last)

    def _enter_fallback(self, why: str, flag: dbc.FaultFlag, t: float) -> None:
        if not self.fallback:
            self.memory.report(why, t)
        self.fault_flags |= flag
        self.fallback = True
        self.good_in_row = 0

    def _on_timeout(self) -> None:
        """No valid WheelSpeed within the timeout: fallback; resynchronise the counter."""
        if self.state is None:
            return
        self.timeouts += 1
        self._enter_fallback("WHEEL_SPEED_TIMEOUT", dbc.FaultFlag.WHEEL_SPEED_TIMEOUT, self._t_last)
        self.rx.reset(dbc.WheelSpeed)
        self.rx.reset(dbc.VehicleSpeedRef)
        self._send_status(EcuMode.FALLBACK)

    def _on_wheel_speed(self, ws: dbc.WheelSpeed, t_rx: float) -> None:
        cfg = self.cfg
        ref = self.refs[ws.seq % REF_SLOTS]
        if ref is not None and ref.seq != ws.seq:
            ref = None  # that slot holds another period's reference
        prev_abs = self._seq_abs if self._seq_last_raw is not None else None
        t = self._t(ws.seq)
        self._t_last = t
        gap = self._seq_abs - prev_abs - 1 if prev_abs is not None else 0  # periods with no usable frame
        y = ws.wheel_speed_meas
        sensor_ok = ws.sensor_status is dbc.SensorStatus.OK
        if gap > 0:
            self.memory.report("LOST_FRAMES", t, gap)
            if gap >= cfg.wheel_speed_timeout_periods and not self.fallback:
                self.timeouts += 1  # found from the sequence (lockstep has no wall clock)
                self._enter_fallback("WHEEL_SPEED_TIMEOUT", dbc.FaultFlag.WHEEL_SPEED_TIMEOUT, t)
        if not sensor_ok:
            self._enter_fallback("SENSOR_DROPOUT", dbc.FaultFlag.SENSOR_DROPOUT, t)
            self.plausibility.reset()
            verdict = "ok"
        else:
            last = self.last_out
            braking = last is not None and last.brake_torque_nm > 0.0
            verdict = self.plausibility.check(y, 1 + max(gap, 0), braking)
        if verdict == "spike":
            self.memory.report("SENSOR_IMPLAUSIBLE", t)
        elif verdict == "stuck":  # stays 'stuck' until the value moves: no good frames meanwhile
            self._enter_fallback("SENSOR_STUCK", dbc.FaultFlag.SENSOR_FAULT, t)
            self.good_in_row = 0
        elif verdict == "fault":  # confirmed implausible: the new level becomes the reference
            self._enter_fallback("SENSOR_IMPLAUSIBLE", dbc.FaultFlag.SENSOR_FAULT, t)
            self.plausibility.reset()
        elif self.fallback and sensor_ok:
            self.good_in_row += 1
            if self.good_in_row >= cfg.recovery_periods:
                self.fallback = False  # debounced: the frames are back; start afresh from them
                self.state = None
                self.fault_flags = dbc.FaultFlag.NONE
        if self.state is None:
            self.state = cfg.initial_state(y)
        elif gap > 0:
            self.state = self.core.skip(self.state, min(gap, 1000))
        v_ref = ref.vehicle_speed_ref_meas if ref is not None else None
        # State feedback without this period's reference speed cannot control: fallback.
        blind = v_ref is None and cfg.feedback == "state"
        inp = EcuInput(y, sensor_ok, ws.brake_demand, v_ref, self.fallback or blind, verdict == "ok", t)
        self.state, out = self.core.step(self.state, inp)
        self._send(dbc.BrakeCmd(self.tx_counter, _BUS_MODE[out.mode], ws.seq, out.brake_torque_nm, self.fault_flags))
        self.tx_counter = (self.tx_counter + 1) & 0xF
        self.last_out = out
        if self._seq_abs % STATUS_EVERY == 0:
            self._send_status(out.mode)
        self.handled += 1
        p11, p12, p22, mu_p = internals(self.state.observer)
        est = out.estimate
        handle_us = (time.perf_counter() - t_rx) * 1e6
        if handle_us > self._period_us and not self.lockstep:
            self.late_periods += 1
        (self.recorder.append if self.recorder is not None else self.rows.append)((
            float(ws.seq), t, y, v_ref if v_ref is not None else math.nan,
            ws.brake_demand, out.brake_torque_nm, out.slip_target, out.s, out.slip_est, est.x1 * self.r_w,
            est.x1, out.k_gain, float(out.saturated), float(out.mode), est.x2, p11, p12, p22, mu_p, handle_us,
        ))  # fmt: skip

    def _send_status(self, mode: EcuMode) -> None:
        out = self.last_out
        if out is not None:
            self._send(dbc.EcuStatus(out.estimate.x1 * self.r_w, out.slip_est, out.slip_target, out.s,
                                     _BUS_MODE[mode], self.fault_flags, self.rejected_total & 0xFF))  # fmt: skip
        n = self.rejections.get  # .get: Counter's own [] for a missing key runs Python code
        self._send(dbc.EcuDiag(n("UNKNOWN_ID", 0) & 0xFF, n("WRONG_DLC", 0) & 0xFF, n("BAD_CRC", 0) & 0xFF,
                               n("REPEATED_COUNTER", 0) & 0xFF, n("SKIPPED_COUNTER", 0) & 0xFF,
                               n("OUT_OF_RANGE", 0) & 0xFF, self.timeouts & 0xFF, 0))  # fmt: skip

    def handle(self, msg: can.Message) -> None:
        """One received python-can message."""
        self.handle_frame(msg.arbitration_id, msg.data, flags_of(msg))

    def handle_frame(self, arbitration_id: int, data: bytes | bytearray, flags: int) -> None:
        """One received frame (the per-frame path); ``flags`` as ``dbc.rawcan.Received``'s."""
        t_rx = time.perf_counter()
        if flags & ERROR:
            self.error_frames += 1
            self.memory.report("ERROR_FRAME", self._t_last)
            return
        if flags & REMOTE:
            return
        r = self.rx.receive(arbitration_id, data, bool(flags & EXTENDED))
        if r is None:
            return
        if isinstance(r, dbc.WheelSpeed):
            self._on_wheel_speed(r, t_rx)
        elif isinstance(r, dbc.VehicleSpeedRef):
            self.refs[r.seq % REF_SLOTS] = r
        elif isinstance(r, dbc.Rejected):
            self._reject(r)
        elif isinstance(r, dbc.BenchControl):
            if r.bench_command is dbc.BenchCommand.START:
                self.lockstep = r.bench_mode is dbc.BenchMode.LOCKSTEP
            elif r.bench_command is dbc.BenchCommand.STOP and self.exit_on_stop:
                self.stop_requested = True
            elif r.bench_command is dbc.BenchCommand.RESET:
                self.state, self._seq_last_raw, self.fallback = None, None, False
                self.rx.reset()
                self.plausibility.reset()

    def run(self, max_idle_s: float | None = None) -> None:
        """Handle frames until STOP, a signal, or ``max_idle_s`` without any frame."""
        idle_since = time.monotonic()
        io = self.io
        while not self.stop_requested:
            f: Received | None = io.recv(self.timeout_s)
            if f is None:
                if not self.fallback and not self.lockstep:
                    self._on_timeout()
                if max_idle_s is not None and time.monotonic() - idle_since > max_idle_s:
                    break
                continue
            idle_since = time.monotonic()
            self.handle_frame(f.arbitration_id, f.data, f.flags)

    def record_to(self, path: Path) -> None:
        """Append what the ECU computes each period to ``path`` (its measurement log, as a
        calibration tool's DAQ list records it)."""
        self.recorder = dbc.RowRecorder(path, RECORD_COLUMNS)
        rec = self.recorder
        # A new DTC is written at once, as an ECU writes its fault memory to non-volatile memory.
        self.memory.on_new = lambda mem: rec.update_meta(fault_memory=mem.as_dict())

    def close_record(self) -> None:
        if self.recorder is not None:
            self.recorder.close(rejections=dict(self.rejections), timeouts=self.timeouts, handled=self.handled,
                                late_periods=self.late_periods, error_frames=self.error_frames,
                                fault_memory=self.memory.as_dict())  # fmt: skip
