"""The ECU as a bus node, sans I/O: frames and the time in, frames and record rows out.

``EcuNode.receive(frame, now_s)`` takes one received frame and returns the frames to send
(``Reaction``). It owns no socket and reads no clock (the way h11 separates protocol from
I/O; with SecOC the driver gives the freshness clock's time too, ``wall_us``), so the process over python-can (``ecu.shell``), the in-process lockstep run and the
tests all drive this same object. Per frame:

* ``VehicleSpeedRef`` is kept for the WheelSpeed of the same period (by seq);
* ``WheelSpeed`` runs the ``Supervisor`` and one pure ``EcuCore.step``, and is answered by
  one ``BrakeCmd`` with the same sequence number; every ``STATUS_EVERY`` periods
  ``EcuStatus`` and ``EcuDiag`` follow;
* ``BenchControl`` starts (its mode says whether time is the wall clock or the sequence),
  stops or resets the node, only in the states where that makes sense
  (``dbc.bench_rules``); every command is logged with its reason;
* anything the bus contract refuses (DLC, E2E CRC, SecOC authenticator and freshness,
  E2E counter, range, unknown ID) is counted per reason and never used; every frame
  also goes to the intrusion detection (``dbc.intrusion``);
* a tester's UDS frames are not the node's: the diagnostic task serves them
  (``ecu.diag_task``) from the state the driver publishes (``ecu.diag_board``).

With a ``dbc.SecOC`` (the key) the node verifies the secured messages and authenticates
its BrakeCmd; without, it ignores their SecOC bytes (the benchmark's unauthenticated
baseline; the ``abs-ecu`` process always has a key). Overloaded, the shell hands it
everything queued at once (``receive_batch``): only the newest accepted WheelSpeed is
answered, the older ones are counted as stale and dropped.

The driver calls ``answered(now_s)`` once the answer is out (the period's handling time,
and in real time whether it missed its deadline) and ``timeout(now_s)`` when no frame came
for ``timeout_s``.
"""

from __future__ import annotations

import math
from typing import Final

import dbc
from dbc import ERROR, EXTENDED, REMOTE, CanFrame
from dbc.bench_rules import BenchLog, BenchVerdict, NodeState, bench_verdict
from dbc.intrusion import IntrusionDetector

from . import record
from .config import EcuConfig
from .core import EcuInput, EcuMode, EcuOutput, EcuState
from .supervisor import Supervisor, Verdict

STATUS_EVERY: Final = 10  # EcuStatus and EcuDiag every 10 periods (10 ms at 1 ms)
REF_SLOTS: Final = 16  # VehicleSpeedRef frames kept, by seq
_BUS_MODE: Final = {m: dbc.EcuMode(int(m)) for m in EcuMode}  # the core's modes as the DBC's (no enum call per frame)
_FALLBACK: Final = EcuMode.FALLBACK
_PREDICT: Final = Verdict.PREDICT
_RECOVERED: Final = Verdict.RECOVERED
_SENSOR_OK: Final = dbc.SensorStatus.OK
_LOCKSTEP: Final = dbc.BenchMode.LOCKSTEP
_V_START: Final = BenchVerdict.START
_V_STOP: Final = BenchVerdict.STOP
_V_RESET: Final = BenchVerdict.RESET
_V_REFUSED: Final = BenchVerdict.REFUSED
NO_FRAMES: Final[list[CanFrame]] = []


class Reaction:
    """What one received frame gives: the frames to send now, and the period's record row
    (None for any frame but an answered WheelSpeed; its ``handle_us`` is filled by ``answered``)."""

    __slots__ = ("frames", "row")

    def __init__(self, frames: list[CanFrame], row: list[float] | None) -> None:
        self.frames, self.row = frames, row


_NOTHING: Final = Reaction(NO_FRAMES, None)


class EcuNode:
    """The ECU on the bus, sans I/O (see the module doc)."""

    cfg: EcuConfig
    supervisor: Supervisor

    def __init__(self, cfg: EcuConfig, *, exit_on_stop: bool = True, secoc: dbc.SecOC | None = None,
                 mode: dbc.BenchMode | None = None) -> None:  # fmt: skip
        self.cfg = cfg
        self.core = cfg.core
        self.r_w = cfg.core.p.r_w
        self.codec = dbc.get_codec()
        self.secoc = secoc
        accept = (dbc.WheelSpeed, dbc.VehicleSpeedRef, dbc.BenchControl)
        self.rx = self.codec.receiver(accept=accept, secoc=secoc)
        self.tx = self.codec.transmitter(secoc)
        self.ids = IntrusionDetector(self.codec, tuple(dbc.frame_id(t) for t in accept))
        self.timeout_s = cfg.wheel_speed_timeout_periods * cfg.period_s
        self.exit_on_stop = exit_on_stop
        # In lockstep (BenchControl START, mode LOCKSTEP) time is the frames' sequence, not
        # the wall clock: a slow bus is no fault, so the wall-clock timeout and the deadline are off.
        # Given at start (``mode``) or by the first START; fixed once the node runs.
        self.fixed_mode = mode
        self.lockstep = mode is _LOCKSTEP
        self.node_state = NodeState.IDLE
        self.bench_log = BenchLog()
        self.stale_dropped = 0  # WheelSpeed frames queued behind a newer one, dropped unanswered
        self._sent_us = 0  # freshness (sender's send time) of the WheelSpeed being answered
        self.state: EcuState | None = None
        self.refs: list[dbc.VehicleSpeedRef | None] = [None] * REF_SLOTS  # by seq mod 16: a late WheelSpeed finds its own
        veh = cfg.core.controller.p
        # The wheel's largest possible acceleration: all the brake plus the best road.
        a_max = (veh.T_max + veh.b2N.hi / veh.b3.lo * veh.mu_p_max) * veh.b3.hi
        self.supervisor = Supervisor(a_max_radps2=a_max, period_s=cfg.period_s,
                                     timeout_periods=cfg.wheel_speed_timeout_periods,
                                     recovery_periods=cfg.recovery_periods)  # fmt: skip
        self.memory = self.supervisor.memory
        self.rejections: dict[str, int] = {}
        self.rejected_total = 0
        self.handled = 0
        self.last_out: EcuOutput | None = None
        self.tx_counter = 0  # BrakeCmd's own alive counter (E2E P2: one step per frame sent)
        self.stop_requested = False
        self._seq_last: int | None = None
        self._seq_abs = 0  # the sequence unwrapped: t = seq_abs * T
        self._t_last = 0.0
        self._rx_s = 0.0  # when the WheelSpeed being answered was read
        self._row: list[float] | None = None
        self._deadline_s = cfg.period_s

    # -- counters the node reports ----------------------------------------------------------

    @property
    def timeouts(self) -> int:
        return self.supervisor.timeouts

    @property
    def late_periods(self) -> int:
        return self.supervisor.late_periods

    @property
    def error_frames(self) -> int:
        return self.supervisor.error_frames

    @property
    def fallback(self) -> bool:
        return self.supervisor.fallback

    @property
    def period_time_s(self) -> float:
        """t_k of the last WheelSpeed handled (the fault memory's time base)."""
        return self._t_last

    def counters(self) -> dict[str, object]:
        """End-of-run counts (the record's header and the process's last line)."""
        s = self.supervisor
        return {"rejections": dict(self.rejections), "timeouts": s.timeouts, "handled": self.handled,
                "late_periods": s.late_periods, "error_frames": s.error_frames, "stale_dropped": self.stale_dropped,
                "authenticated": self.secoc is not None, "intrusion": self.ids.report(),
                "bench_commands": self.bench_log.entries, "ended_by": self.bench_log.ended_by,
                "fault_memory": self.memory.as_dict()}  # fmt: skip

    # -- frames in --------------------------------------------------------------------------

    def receive(self, frame: CanFrame, now_s: float, wall_us: int | None = None) -> Reaction:
        """One received frame at ``now_s`` (any monotonic clock, seconds); ``wall_us``: the
        SecOC freshness clock then (the wall clock in us; None: the SecOC clock's own now)."""
        ws = self._take(frame, now_s, wall_us)
        return _NOTHING if ws is None else self._on_wheel_speed(ws, now_s, wall_us)

    def receive_batch(self, frames: list[CanFrame], now_s: float, wall_us: int | None = None) -> Reaction:
        """Everything that was queued, read at ``now_s``: each frame checked and counted in
        order, and only the newest accepted WheelSpeed answered; the older ones are stale
        (their answer would come too late to be any use) and dropped, counted."""
        newest: dbc.WheelSpeed | None = None
        sent_us = 0
        for f in frames:
            ws = self._take(f, now_s, wall_us)
            if ws is not None:
                if newest is not None:
                    self.stale_dropped += 1
                    self.memory.report("STALE_DROPPED", self._t_last)
                newest, sent_us = ws, self._sent_us
        if newest is None:
            return _NOTHING
        self._sent_us = sent_us
        return self._on_wheel_speed(newest, now_s, wall_us)

    def _take(self, frame: CanFrame, now_s: float, wall_us: int | None) -> dbc.WheelSpeed | None:
        """Check one frame and act on all but a WheelSpeed, which is returned to answer."""
        flags = frame.flags
        if flags & ERROR:
            self.supervisor.error_frame(self._t_last)
            return None
        if flags & REMOTE:
            return None
        fid = frame.arbitration_id
        r = self.rx.receive(fid, frame.data, bool(flags & EXTENDED), wall_us)
        # The intrusion detection's time: the wall clock in real time, the sequence in lockstep.
        self.ids.frame(fid, frame.data, self._t_last if self.lockstep else now_s, r)
        if r is None:
            return None
        if isinstance(r, dbc.WheelSpeed):
            if self.secoc is not None:
                self._sent_us = self.rx.freshness(dbc.WheelSpeed)
            return r
        if isinstance(r, dbc.VehicleSpeedRef):
            self.refs[r.seq % REF_SLOTS] = r
        elif isinstance(r, dbc.Rejected):
            key = r.reason.name
            self.rejections[key] = self.rejections.get(key, 0) + 1
            self.rejected_total += 1
            self.supervisor.rejected(r.reason, self._t_last)
        elif isinstance(r, dbc.BenchControl):
            self._on_bench_control(r)
        return None

    def _on_bench_control(self, r: dbc.BenchControl) -> None:
        verdict = bench_verdict(self.node_state, r, self.fixed_mode)
        entry = self.bench_log.add(r, verdict, self._t_last)
        if verdict is _V_START:
            self.lockstep = r.bench_mode is _LOCKSTEP
            self.fixed_mode = r.bench_mode
            self.node_state = NodeState.RUNNING
        elif verdict is _V_STOP:
            self.memory.report(f"BENCH_{r.bench_command.name}_{r.bench_reason.name}", self._t_last)
            if self.exit_on_stop:
                self.bench_log.end(entry)
                self.stop_requested = True
        elif verdict is _V_RESET:
            self.memory.report(f"BENCH_{r.bench_command.name}_{r.bench_reason.name}", self._t_last)
            self.state, self._seq_last = None, None
            self.rx.reset()
            self.supervisor.reset()
        else:
            self.memory.report("BENCH_REFUSED", self._t_last)

    def _period_time(self, seq: int) -> tuple[float, int]:
        """t_k from the sequence number unwrapped across 65535 -> 0 (a restarted ECU joins a
        running stop at the right time), and the periods skipped since the last frame."""
        last = self._seq_last
        if last is None:
            self._seq_abs, gap = seq, 0
        else:
            step = dbc.seq_step(seq, last)
            self._seq_abs += step
            gap = step - 1 if step > 1 else 0
        self._seq_last = seq
        return self._seq_abs * self.cfg.period_s, gap

    def _on_wheel_speed(self, ws: dbc.WheelSpeed, now_s: float, wall_us: int | None) -> Reaction:
        cfg = self.cfg
        self._rx_s = now_s
        if self.node_state is NodeState.IDLE:  # running without a START: real time, fixed from now on
            self.node_state = NodeState.RUNNING
            if self.fixed_mode is None:
                self.fixed_mode = _LOCKSTEP if self.lockstep else dbc.BenchMode.REALTIME
        ref = self.refs[ws.seq % REF_SLOTS]
        if ref is not None and ref.seq != ws.seq:
            ref = None  # that slot holds another period's reference
        t, gap = self._period_time(ws.seq)
        self._t_last = t
        y = ws.wheel_speed_meas
        sensor_ok = ws.sensor_status is _SENSOR_OK
        last = self.last_out
        sup = self.supervisor
        locked = not sensor_ok and self.state is not None and self.core.reads_dark_as_locked(self.state)
        verdict = sup.wheel_speed(t, gap, y, sensor_ok, last is not None and last.brake_torque_nm > 0.0, locked)
        if verdict is _RECOVERED:
            self.state = None  # start afresh from the fresh measurements
        if self.state is None:
            self.state = cfg.initial_state(y)
        elif gap > 0:
            self.state = self.core.skip(self.state, min(gap, 1000))
        v_ref = ref.vehicle_speed_ref_meas if ref is not None else None
        # State feedback without this period's reference speed cannot control: fallback.
        blind = v_ref is None and cfg.feedback == "state"
        inp = EcuInput(y, sensor_ok, ws.brake_demand, v_ref, sup.fallback or blind, verdict is not _PREDICT, t)
        self.state, out = self.core.step(self.state, inp)
        fid, data = self.tx.encode(dbc.BrakeCmd(self.tx_counter, _BUS_MODE[out.mode], ws.seq, out.brake_torque_nm,
                                                   sup.fault_flags), wall_us or 0)  # fmt: skip
        frames = [CanFrame(fid, data)]
        self.tx_counter = (self.tx_counter + 1) & 0xF
        self.last_out = out
        if self._seq_abs % STATUS_EVERY == 0:
            self._status_frames(out.mode, frames)
        self.handled += 1
        row = record.row(ws.seq, t, inp, out, self.state, self.r_w, math.nan)
        self._row = row
        return Reaction(frames, row)

    def answered(self, now_s: float, wall_us: int | None = None) -> float:
        """The answer to the last WheelSpeed went out at ``now_s`` (``wall_us`` on the SecOC
        freshness clock, None: that clock's own now): its handling time [us]
        (written into its row). In real time a period whose answer took longer than the
        period itself is late: counted, DEADLINE_MISS raised, reported in EcuDiag. With
        SecOC the WheelSpeed's freshness is its send time, so a frame that waited in a
        queue (an overloaded ECU) is late too, however fast it was handled then."""
        handle_s = now_s - self._rx_s
        if not self.lockstep:
            age_s = handle_s
            if self._sent_us and self.secoc is not None:
                sent_at = self.secoc.clock_us() if wall_us is None else wall_us
                age_s = max(age_s, (sent_at - self._sent_us) * 1e-6)
            if age_s > self._deadline_s:
                self.supervisor.late(self._t_last)
        handle_us = handle_s * 1e6
        if self._row is not None:
            self._row[-1] = handle_us
            self._row = None
        return handle_us

    def timeout(self, now_s: float) -> list[CanFrame]:
        """No frame for ``timeout_s`` (real time only): fallback, counter references resynchronised."""
        if self.state is None or self.lockstep or not self.supervisor.timeout(self._t_last):
            return NO_FRAMES
        self.rx.reset(dbc.WheelSpeed)
        self.rx.reset(dbc.VehicleSpeedRef)
        frames: list[CanFrame] = []
        self._status_frames(_FALLBACK, frames)
        return frames

    def _status_frames(self, mode: EcuMode, frames: list[CanFrame]) -> None:
        codec, sup = self.codec, self.supervisor
        out = self.last_out
        if out is not None:
            fid, data = codec.encode(dbc.EcuStatus(out.estimate.x1 * self.r_w, out.slip_est, out.slip_target, out.s,
                                                   _BUS_MODE[mode], sup.fault_flags, self.rejected_total & 0xFF))  # fmt: skip
            frames.append(CanFrame(fid, data))
        n = self.rejections.get
        fid, data = codec.encode(dbc.EcuDiag(n("UNKNOWN_ID", 0) & 0xFF, n("WRONG_DLC", 0) & 0xFF, n("BAD_CRC", 0) & 0xFF,
                                             n("REPEATED_COUNTER", 0) & 0xFF, n("SKIPPED_COUNTER", 0) & 0xFF,
                                             n("OUT_OF_RANGE", 0) & 0xFF, sup.timeouts & 0xFF,
                                             sup.late_periods & 0xFF, n("BAD_MAC", 0) & 0xFF,
                                             n("STALE_FRESHNESS", 0) & 0xFF, self.bench_log.refused & 0xFF,
                                             self.stale_dropped & 0xFF, self.ids.events & 0xFF,
                                             self.ids.last[0], self.ids.last[1]))  # fmt: skip
        frames.append(CanFrame(fid, data))
