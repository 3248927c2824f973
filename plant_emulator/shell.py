"""The plant emulator node's I/O shell over a ``can.BusABC`` (``PlantNode``); ``plant_emulator.node`` is its process.

Every ECU period k the node reads the sensors (``Plant.measure``), sends
``VehicleSpeedRef`` and then ``WheelSpeed`` with sequence number k, waits for the
``BrakeCmd`` that answers k, and integrates the period (``Plant.advance``) with that
torque request latched, as an actuator driver latches its set-point at the period
boundary. Timing modes:

* ``lockstep``: period k is integrated only after BrakeCmd k arrives; no answer within
  ``--cmd-timeout`` counts as a loss. It runs as fast as the bus allows and gives the
  same result on any machine (and the same trace as ``abs-bench sim``).
* ``realtime``: period k's frames go out at t0 + k T on the monotonic clock (sleep, then
  spin on the clock for the last stretch), computed ahead: BrakeCmd k is latched as soon
  as it comes, then period k is integrated and period k + 1's frames are made while
  waiting for t0 + (k + 1) T, so the frames' timing does not depend on how long the
  computing takes. If the answer to k has not come by then, the newest BrakeCmd received
  is applied, whichever period it answers, and the period counts as late; if no command
  at all came, as missing.

Without any command for ``cmd_loss_limit`` periods in a row the plant applies the
driver's demand alone (the valves of a silent ABS open: conventional braking); a
BrakeCmd in mode FALLBACK asks for the same. The node records its own ground truth every period
(``--record``, an .npz) because the frames carry scaled, quantised signals.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import can

import dbc
from dbc.rawcan import ERROR, EXTENDED, REMOTE, FrameIO, Received, received
from scenarios.faults import Fault

from .faults import FaultInjector
from .plant import Plant, PlantConfig, noise_samples
from .sensor import SensorStatus

TRUTH_EVERY = 10  # PlantTruth every 10 periods (10 ms at 1 ms)
SOAK_PAUSE_PERIODS = 30  # silence between the stops of a soak: longer than the ECU's timeout
SPIN_S = 200e-6  # the last 200 us before a deadline are spun, not slept (sleep overshoots)

# Enum members looked up once: an Enum class attribute costs ~100 ns, per frame.
_WS_OK: Final = dbc.SensorStatus.OK
_WS_DROPOUT: Final = dbc.SensorStatus.DROPOUT
_REF_OK: Final = dbc.RefSensorStatus.OK
_ECU_FALLBACK: Final = dbc.EcuMode.FALLBACK
_SENSOR_OK: Final = SensorStatus.OK

Outgoing = tuple[int, bytes] | can.Message  # (ID, payload) from the codec, or the injector's message

RECORD_COLUMNS = (
    "seq", "t_s", "v_mps", "omega_v_radps", "omega_w_radps", "slip", "mu", "mu_peak_road", "distance_m",
    "omega_w_meas_radps", "v_ref_mps", "brake_demand_nm", "brake_torque_cmd_nm", "brake_torque_nm",
    "substeps", "cmd_received", "cmd_late",
)  # fmt: skip


@dataclass
class PlantCounters:
    """What went wrong with the commands: lost (timeout), late (after the deadline),
    rejected (bad CRC, counter, DLC, range) and unknown IDs seen."""

    periods: int = 0
    lost: int = 0
    late: int = 0
    rejected: int = 0
    unknown_ids: int = 0
    late_periods: int = 0  # the plant itself missed its own deadline (realtime)
    fallback_periods: int = 0  # the driver's demand alone was applied
    rejections: dict[str, int] = field(default_factory=dict)


class PlantNode:
    """The plant emulator on a bus: ``run`` drives the pure ``Plant`` until the stop."""

    def __init__(self, cfg: PlantConfig, bus: can.BusABC, *, end_time_s: float, stop_speed_mps: float,
                 mode: str = "lockstep", seed: int = 0, cmd_timeout_s: float = 1.0,
                 cmd_loss_limit: int = 3, faults: tuple[Fault, ...] = ()) -> None:  # fmt: skip
        self.cfg, self.bus, self.mode = cfg, bus, mode
        self.io = FrameIO(bus)  # on socketcan, the bus's raw socket (dbc/rawcan.py)
        self.plant = Plant(cfg)
        self.n_max = int(round(end_time_s / cfg.period_s))
        self.stop_speed = stop_speed_mps
        self.noise = noise_samples(seed, self.n_max).tolist()  # Python floats: numpy scalars are slow in scalar code
        self.cmd_timeout_s = cmd_timeout_s
        self.cmd_loss_limit = cmd_loss_limit
        self.injector = FaultInjector(faults, cfg.period_s, seed) if faults else None
        self._answerable = True
        self.codec = dbc.get_codec()
        self.rx = self.codec.receiver(accept=(dbc.BrakeCmd, dbc.BenchControl))
        self.counters = PlantCounters()
        self.recorder: dbc.RowRecorder | None = None
        self.rows: list[tuple[float, ...]] = []  # kept in memory when there is no recorder (tests)
        self.stop_requested = False
        self.stopped = False  # the run ended below the stop speed (not at the end time)
        self._pending: dbc.BrakeCmd | None = None  # the newest BrakeCmd received
        self._cmds_received = 0

    # -- receive path ---------------------------------------------------------------------

    def _handle(self, msg: can.Message) -> None:
        self._handle_frame(received(msg))

    def _handle_frame(self, f: Received) -> None:
        if f.flags & (ERROR | REMOTE):
            return
        r = self.rx.receive(f.arbitration_id, f.data, bool(f.flags & EXTENDED))
        if r is None:
            return
        if isinstance(r, dbc.Rejected):
            if r.reason is dbc.Rejection.UNKNOWN_ID:
                self.counters.unknown_ids += 1
            else:
                self.counters.rejected += 1
                key = r.reason.name
                self.counters.rejections[key] = self.counters.rejections.get(key, 0) + 1
        elif isinstance(r, dbc.BrakeCmd):
            self._pending = r
            self._cmds_received += 1
        elif isinstance(r, dbc.BenchControl) and r.bench_command in (dbc.BenchCommand.STOP, dbc.BenchCommand.RESET):
            self.stop_requested = True

    def wait_start(self, timeout_s: float) -> bool:
        """Wait for BenchControl START (the bench's go); False on STOP or timeout."""
        deadline = time.monotonic() + timeout_s
        while not self.stop_requested:
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            f = self.io.recv(min(left, 0.1))
            if f is None or f.flags & (ERROR | REMOTE):
                continue
            r = self.rx.receive(f.arbitration_id, f.data, bool(f.flags & EXTENDED))
            if isinstance(r, dbc.BenchControl):
                if r.bench_command is dbc.BenchCommand.START:
                    return True
                if r.bench_command is dbc.BenchCommand.STOP:
                    return False
        return False

    def _await_answer(self, seq: int, deadline: float, drain: bool) -> dbc.BrakeCmd | None:
        """Receive (blocking, no polling) until BrakeCmd ``seq`` has come or the deadline
        passes; frames other than the answer are handled on the way (a newer or older
        command is kept too). ``drain``: at the deadline, even one already past, read what
        is queued, so that a node running behind its clock still takes the newest command."""
        io = self.io
        while not self.stop_requested:
            p = self._pending
            if p is not None and p.seq == seq:
                return p
            left = deadline - time.monotonic()
            if left <= 0:
                break
            f = io.recv(left)
            if f is not None:
                self._handle_frame(f)
        while drain and not self.stop_requested and (f := io.recv(0.0)) is not None:
            self._handle_frame(f)
        p = self._pending
        return p if p is not None and p.seq == seq else None

    def _sleep_until(self, t: float) -> None:
        """Sleep, then spin on the clock (no syscall) for the last SPIN_S, up to monotonic ``t``."""
        left = t - time.monotonic()
        if left > SPIN_S:
            time.sleep(left - SPIN_S)
        while time.monotonic() < t:
            pass

    # -- the loop -------------------------------------------------------------------------

    def _send(self, frame: Any) -> None:
        frame_id, data = self.codec.encode(frame)
        self.io.send(frame_id, data)

    def _transmit(self, frames: list[Outgoing]) -> None:
        io = self.io
        for f in frames:
            if isinstance(f, can.Message):
                io.send_message(f)  # the fault injector's frames, error frames too
            else:
                io.send(f[0], f[1])

    def begin(self) -> None:
        """Before the first period: the initial state and the clock's origin."""
        self._st = self.plant.initial()
        self._request = self._st.brake_nm
        self._no_cmd_for = 0
        self._t0 = time.monotonic()

    def send_period(self, k: int, n: int | None = None) -> int:
        """Read the sensors at t_k and send VehicleSpeedRef and WheelSpeed; returns the seq.
        ``n`` numbers the period on the bus (it runs on across the stops of a soak)."""
        seq, frames = self.prepare_period(k, n)
        self._transmit(frames)
        return seq

    def prepare_period(self, k: int, n: int | None = None) -> tuple[int, list[Outgoing]]:
        """Read the sensors at t_k and make period k's frames (``send_period`` without the send)."""
        self._st, meas = self.plant.measure(self._st, *self.noise[k])
        self._meas = meas
        n = k if n is None else n
        seq, ctr = n & 0xFFFF, n & 0xF
        status = _WS_OK if meas.status is _SENSOR_OK else _WS_DROPOUT
        ref = dbc.VehicleSpeedRef(ctr, _REF_OK, seq, meas.v_ref_mps)
        ws = dbc.WheelSpeed(ctr, status, seq, meas.omega_w_radps, meas.brake_demand_nm)
        if self.injector is None:
            codec = self.codec
            return seq, [codec.encode(ref), codec.encode(ws)]
        frames = self.injector.period(k, ref, ws)
        self._answerable = frames.answerable
        return seq, list(frames.messages)

    def await_command(self, k: int, seq: int) -> tuple[dbc.BrakeCmd | None, bool]:
        """The command to latch for period k, and whether it came late (see the module doc)."""
        c = self.counters
        before = self._cmds_received
        if self.mode == "lockstep":
            # No answer can come to a frame the injector kept back or broke; and a silent ECU
            # (three losses in a row) is not waited for the full timeout at every period.
            wait = self.cmd_timeout_s if self._no_cmd_for < self.cmd_loss_limit else min(self.cmd_timeout_s, 0.01)
            cmd = self._await_answer(seq, time.monotonic() + (wait if self._answerable else 0.0), drain=False)
            c.lost += cmd is None
            return cmd, False
        deadline = self._t0 + (k + 1) * self.cfg.period_s
        answer = self._await_answer(seq, deadline, drain=True)
        if time.monotonic() > deadline + self.cfg.period_s:
            c.late_periods += 1  # this node fell a whole period behind its clock
        fresh = self._cmds_received > before
        if answer is None:
            c.late += fresh
            c.lost += not fresh
        return (self._pending if fresh else None), answer is None and fresh  # the newest, whichever it answers

    def end_period(self, k: int, seq: int, cmd: dbc.BrakeCmd | None, late: bool) -> bool:
        """Latch the request, integrate period k, record it; False once the car has stopped."""
        plant, c, meas, st = self.plant, self.counters, self._meas, self._st
        received = cmd is not None
        self._no_cmd_for = 0 if received else self._no_cmd_for + 1
        if self._no_cmd_for >= self.cmd_loss_limit or (cmd is not None and cmd.ecu_mode is _ECU_FALLBACK):
            self._request = meas.brake_demand_nm  # conventional braking: the driver's demand alone
            c.fallback_periods += 1
        elif cmd is not None:
            self._request = cmd.brake_torque_req
        request = self._request
        new, res = plant.advance(st, request)
        r_w = self.cfg.vehicle.r_w
        (self.recorder.append if self.recorder is not None else self.rows.append)((
            float(seq), plant.t(st), r_w * st.x1, st.x1, st.x2, plant.slip(st), plant.mu(st), res.mu_peak,
            st.distance_m, meas.omega_w_radps, meas.v_ref_mps, meas.brake_demand_nm, request,
            res.brake_mean_nm, float(res.substeps), float(received), float(late),
        ))  # fmt: skip
        if k % TRUTH_EVERY == 0 and not (self.injector is not None and self.injector.silent(plant.t(st))):
            self._send(dbc.PlantTruth(r_w * st.x1, st.x2, plant.slip(st), res.mu_peak, res.brake_mean_nm))
        c.periods += 1
        self._st = new
        if plant.speed_mps(new) < self.stop_speed:
            self.stopped = True
            return False
        return True

    def run(self, soak_until_s: float | None = None) -> PlantCounters:
        """The node's loop: one period after the other until the stop, the end time or STOP.

        With ``soak_until_s`` the stop is repeated until that much wall time has passed: after
        each stop the plant is silent for ``SOAK_PAUSE_PERIODS`` (the ECU times out and, when
        frames return, starts afresh), then a new stop begins; the sequence number runs on,
        so the capture of a soak is one unbroken sequence.
        """
        t_end = None if soak_until_s is None else time.monotonic() + soak_until_s
        base = 0
        self.stops = 0
        while True:
            self.begin()
            realtime = self.mode == "realtime"
            ahead: tuple[int, list[Outgoing]] = self.prepare_period(0, base) if realtime else (0, [])
            self._t0 = time.monotonic()  # the clock starts with the first frames ready
            for k in range(self.n_max):
                if self.stop_requested:
                    break
                if realtime:
                    # The frames, made during the last wait, go out right at the period's start.
                    self._sleep_until(self._t0 + k * self.cfg.period_s)
                    seq, frames = ahead
                    self._transmit(frames)
                else:
                    seq = self.send_period(k, base + k)
                cmd, late = self.await_command(k, seq)
                if not self.end_period(k, seq, cmd, late):
                    break
                if realtime and k + 1 < self.n_max:
                    ahead = self.prepare_period(k + 1, base + k + 1)
            self.stops += 1
            base += self.counters.periods - base
            if t_end is None or self.stop_requested or time.monotonic() >= t_end:
                return self.counters
            pause_until = time.monotonic() + SOAK_PAUSE_PERIODS * self.cfg.period_s
            while time.monotonic() < pause_until and not self.stop_requested:
                f = self.io.recv(max(0.0, pause_until - time.monotonic()))
                if f is not None:
                    self._handle_frame(f)

    def record_to(self, path: Path) -> None:
        """Append the ground truth of every period to ``path`` as it is computed."""
        self.recorder = dbc.RowRecorder(path, RECORD_COLUMNS)

    def close_record(self) -> None:
        if self.recorder is not None:
            c = self.counters
            self.recorder.close(stopped=self.stopped, periods=c.periods, lost=c.lost, late=c.late,
                                rejected=c.rejected, unknown_ids=c.unknown_ids, late_periods=c.late_periods,
                                fallback_periods=c.fallback_periods, rejections=c.rejections)  # fmt: skip
