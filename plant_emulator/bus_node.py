"""The plant emulator as a bus node, sans I/O: periods and received frames in, frames and
record rows out.

Every ECU period k the node reads the sensors (``Plant.measure``) and gives the frames of
the period (``period``: ``VehicleSpeedRef`` and ``WheelSpeed`` with sequence number k,
through the fault injector when faults are set). The driver hands it every frame it
receives (``receive``: the newest ``BrakeCmd`` is kept); when the period's wait is over
it asks for the command to latch (``command``), and ``end_period`` integrates the period
(``Plant.advance``) with that torque request held, as an actuator driver latches its
set-point at the period boundary, and returns the period's record row.

It owns no socket and reads no clock: the driver decides how long to wait (``wait_s`` in
lockstep, the period boundary in real time) and says whether the node fell behind.

* Lockstep: period k's command is the BrakeCmd answering k; none is a loss.
* Real time: the newest BrakeCmd received during the period, whichever period it answers;
  it counts as late when it does not answer k, and none at all as missing.

Without any command for ``cmd_loss_limit`` periods in a row the plant applies the
driver's demand alone (the valves of a silent ABS open: conventional braking); a BrakeCmd
in mode FALLBACK asks for the same. Overload: a command answering a period more than
``MAX_CMD_AGE_PERIODS`` before the current one (its echoed sequence number tells) is
refused and counted as stale, and a request is never held longer than that past the
period it answers: so no command older than that is ever applied, and without a fresh
one the plant brakes with the driver's demand. Stale commands and periods the plant fell
behind its clock raise DEADLINE_MISS in its summary.

With a ``dbc.SecOC`` (the key) the received BrakeCmd and BenchControl are verified and
the sensor frames authenticated; BenchControl obeys ``dbc.bench_rules``, and every frame
goes to the intrusion detection (``dbc.intrusion``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final

import dbc
from dbc import ERROR, EXTENDED, REMOTE, CanFrame
from dbc.bench_rules import BenchLog, BenchVerdict, NodeState, bench_verdict
from dbc.intrusion import IntrusionDetector
from scenarios.faults import Fault

from . import record
from .fault_injector import FaultInjector
from .plant import Plant, PlantConfig, noise_samples
from .sensor import SensorStatus

TRUTH_EVERY: Final = 10  # PlantTruth every 10 periods (10 ms at 1 ms)
MAX_CMD_AGE_PERIODS: Final = 3  # the oldest command applied answers the period 3 periods back
SILENT_ECU_WAIT_S: Final = 0.01  # lockstep: how long to wait for an ECU that has missed cmd_loss_limit answers

# Enum members looked up once: an Enum class attribute costs ~100 ns, per frame.
_WS_OK: Final = dbc.SensorStatus.OK
_WS_DROPOUT: Final = dbc.SensorStatus.DROPOUT
_REF_OK: Final = dbc.RefSensorStatus.OK
_ECU_FALLBACK: Final = dbc.EcuMode.FALLBACK
_SENSOR_OK: Final = SensorStatus.OK
_UNKNOWN_ID: Final = dbc.Rejection.UNKNOWN_ID
_NAN: Final = float("nan")


@dataclass
class PlantCounters:
    """What went wrong with the commands: lost (none came), late (it answered an earlier
    period), rejected (bad CRC, counter, DLC, range) and unknown IDs seen."""

    periods: int = 0
    lost: int = 0
    late: int = 0
    rejected: int = 0
    unknown_ids: int = 0
    late_periods: int = 0  # the plant itself fell a whole period behind its clock (real time)
    stale: int = 0  # commands refused as older than MAX_CMD_AGE_PERIODS
    fallback_periods: int = 0  # the driver's demand alone was applied
    rejections: dict[str, int] = field(default_factory=dict)


class PeriodEnd:
    """What ending a period gives: its record row, frames to send (PlantTruth), and whether
    the stop goes on (False once the car is below the stop speed)."""

    __slots__ = ("row", "frames", "running")

    def __init__(self, row: list[float], frames: list[CanFrame], running: bool) -> None:
        self.row, self.frames, self.running = row, frames, running


class PlantNode:
    """The plant emulator on the bus, sans I/O (see the module doc)."""

    def __init__(self, cfg: PlantConfig, *, end_time_s: float, stop_speed_mps: float, lockstep: bool = True,
                 seed: int = 0, cmd_loss_limit: int = 3, faults: tuple[Fault, ...] = (),
                 secoc: dbc.SecOC | None = None) -> None:  # fmt: skip
        self.cfg = cfg
        self.lockstep = lockstep
        self.plant = Plant(cfg)
        self.n_max = int(round(end_time_s / cfg.period_s))
        self.stop_speed = stop_speed_mps
        self.noise = noise_samples(seed, self.n_max).tolist()  # Python floats: numpy scalars are slow in scalar code
        self.cmd_loss_limit = cmd_loss_limit
        self.injector = FaultInjector(faults, cfg.period_s, seed) if faults else None
        self.answerable = True  # period k's WheelSpeed went out intact: an answer can come
        self.codec = dbc.get_codec()
        self.secoc = secoc
        self.rx = self.codec.receiver(accept=(dbc.BrakeCmd, dbc.BenchControl), secoc=secoc)
        self.tx = self.codec.transmitter(secoc)
        self.ids = IntrusionDetector(self.codec, (dbc.frame_id(dbc.BrakeCmd), dbc.frame_id(dbc.BenchControl)))
        self.mode = dbc.BenchMode.LOCKSTEP if lockstep else dbc.BenchMode.REALTIME
        self.node_state = NodeState.IDLE
        self.bench_log = BenchLog()
        self._t_s = 0.0  # the current period's time t_k (the intrusion detection's clock)
        self.counters = PlantCounters()
        self.started = False  # BenchControl START seen
        self.stop_requested = False  # BenchControl STOP or RESET, or a signal
        self.stopped = False  # the run ended below the stop speed (not at the end time)
        self.pending: dbc.BrakeCmd | None = None  # the newest BrakeCmd received
        self._cmds_received = 0
        self._cmds_before = 0  # received when the period began
        self.begin()

    def begin(self) -> None:
        """A new stop: the initial state."""
        self._st = self.plant.initial()
        self._request = self._st.brake_nm
        self._no_cmd_for = 0
        self._request_k = 0  # the period the held request answers
        self._cmd_held = False  # the request held is an ECU's command (not the start's, nor the driver's demand)
        self._cmds_before = self._cmds_received

    # -- frames in --------------------------------------------------------------------------

    def receive(self, frame: CanFrame, wall_us: int | None = None) -> None:
        """One received frame: a BrakeCmd becomes the newest command; STOP or RESET ends the
        run. ``wall_us``: the SecOC freshness clock at receipt (None: that clock's own now)."""
        if frame.flags & (ERROR | REMOTE):
            return
        fid = frame.arbitration_id
        r = self.rx.receive(fid, frame.data, bool(frame.flags & EXTENDED), wall_us)
        self.ids.frame(fid, frame.data, self._t_s, r)
        if r is None:
            return
        if isinstance(r, dbc.BrakeCmd):
            self.pending = r
            self._cmds_received += 1
        elif isinstance(r, dbc.Rejected):
            c = self.counters
            if r.reason is _UNKNOWN_ID:
                c.unknown_ids += 1
            else:
                c.rejected += 1
                key = r.reason.name
                c.rejections[key] = c.rejections.get(key, 0) + 1
        elif isinstance(r, dbc.BenchControl):
            verdict = bench_verdict(self.node_state, r, self.mode)
            entry = self.bench_log.add(r, verdict, self._t_s)
            if verdict is BenchVerdict.START:
                self.started = True
                self.node_state = NodeState.RUNNING
            elif verdict is BenchVerdict.STOP or verdict is BenchVerdict.RESET:
                self.bench_log.end(entry)
                self.stop_requested = True

    def answer(self, seq: int) -> dbc.BrakeCmd | None:
        """The BrakeCmd answering period ``seq``, if it has come."""
        p = self.pending
        return p if p is not None and p.seq == seq else None

    def wait_s(self, cmd_timeout_s: float) -> float:
        """Lockstep: how long to wait for this period's answer. None can come to a frame the
        injector kept back or broke, and a silent ECU is not waited for at every period."""
        if not self.answerable:
            return 0.0
        return cmd_timeout_s if self._no_cmd_for < self.cmd_loss_limit else min(cmd_timeout_s, SILENT_ECU_WAIT_S)

    # -- the period -------------------------------------------------------------------------

    def period(self, k: int, n: int | None = None, send_us: int = 0) -> tuple[int, list[CanFrame]]:
        """Read the sensors at t_k; the period's sequence number and frames. ``n`` numbers the
        period on the bus (it runs on across the stops of a soak); ``send_us``: when the
        frames will go out (their SecOC freshness), default now."""
        self.node_state = NodeState.RUNNING
        self._t_s = k * self.cfg.period_s
        self._st, meas = self.plant.measure(self._st, *self.noise[k])
        self._meas = meas
        n = k if n is None else n
        seq, ctr = n & 0xFFFF, n & 0xF
        status = _WS_OK if meas.status is _SENSOR_OK else _WS_DROPOUT
        ref = dbc.VehicleSpeedRef(ctr, _REF_OK, seq, meas.v_ref_mps)
        ws = dbc.WheelSpeed(ctr, status, seq, meas.omega_w_radps, meas.brake_demand_nm)
        tx = self.tx
        if self.injector is None:
            ref_id, ref_data = tx.encode(ref, send_us)
            ws_id, ws_data = tx.encode(ws, send_us)
            return seq, [CanFrame(ref_id, ref_data), CanFrame(ws_id, ws_data)]
        frames = self.injector.period(k, ref, ws, lambda f: tx.encode(f, send_us))
        self.answerable = frames.answerable
        return seq, frames.frames

    def command(self, seq: int, behind: bool = False) -> tuple[dbc.BrakeCmd | None, bool]:
        """The command to latch for period ``seq`` once its wait is over, and whether it is
        late; ``behind``: the driver fell a whole period behind its clock (real time)."""
        c = self.counters
        answer = self.answer(seq)
        if self.lockstep:
            c.lost += answer is None
            return answer, False
        c.late_periods += behind
        fresh = self._cmds_received > self._cmds_before
        if answer is None:
            c.late += fresh
            c.lost += not fresh
        cmd = self.pending if fresh else None
        if cmd is not None and dbc.seq_step(seq, cmd.seq) > MAX_CMD_AGE_PERIODS:
            c.stale += 1  # too old to be any use: refused, as if none had come
            return None, True
        return cmd, answer is None and fresh

    def end_period(self, k: int, seq: int, cmd: dbc.BrakeCmd | None, late: bool) -> PeriodEnd:
        """Latch the request, integrate period k; its row, PlantTruth, and whether the stop goes on."""
        plant, c, meas, st = self.plant, self.counters, self._meas, self._st
        received = cmd is not None
        self._no_cmd_for = 0 if received else self._no_cmd_for + 1
        if cmd is not None:
            self._request_k = k - dbc.seq_step(seq, cmd.seq)
        too_old = not received and k - self._request_k > MAX_CMD_AGE_PERIODS
        if self._no_cmd_for >= self.cmd_loss_limit or too_old or (cmd is not None and cmd.ecu_mode is _ECU_FALLBACK):
            self._request = meas.brake_demand_nm  # conventional braking: the driver's demand alone
            c.fallback_periods += 1
            self._cmd_held = False
        elif cmd is not None:
            self._request = cmd.brake_torque_req
            self._cmd_held = True
        new, res = plant.advance(st, self._request)
        age = float(k - self._request_k) if self._cmd_held else _NAN  # the record shows no request is held too long
        row = record.row(plant, seq, st, meas, self._request, res, received, late, age)
        frames: list[CanFrame] = []
        if k % TRUTH_EVERY == 0 and not (self.injector is not None and self.injector.silent(plant.t(st))):
            r_w = self.cfg.vehicle.r_w
            fid, data = self.codec.encode(dbc.PlantTruth(r_w * st.x1, st.x2, plant.slip(st), res.mu_peak,
                                                         res.brake_mean_nm))  # fmt: skip
            frames.append(CanFrame(fid, data))
        c.periods += 1
        self._st = new
        self._cmds_before = self._cmds_received
        running = plant.speed_mps(new) >= self.stop_speed
        self.stopped = not running
        return PeriodEnd(row, frames, running)

    def summary(self) -> dict[str, object]:
        """End-of-run counts (the record's header)."""
        c = self.counters
        flags = ["DEADLINE_MISS"] if c.late_periods or c.stale else []
        return {"stopped": self.stopped, "periods": c.periods, "lost": c.lost, "late": c.late, "rejected": c.rejected,
                "unknown_ids": c.unknown_ids, "late_periods": c.late_periods, "stale": c.stale,
                "max_cmd_age_periods": MAX_CMD_AGE_PERIODS, "fault_flags": flags,
                "fallback_periods": c.fallback_periods, "rejections": c.rejections,
                "authenticated": self.secoc is not None, "intrusion": self.ids.report(),
                "bench_commands": self.bench_log.entries, "ended_by": self.bench_log.ended_by}  # fmt: skip
