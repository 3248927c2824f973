"""UDS on real SocketCAN: ``abs-bench run`` on vcan0 with a 20-period WheelSpeed drop, and
a tester beside it (udsoncan over the kernel's ISO-TP where it has the can-isotp module,
else can-isotp's user-space stack; can-utils' isotpsend/isotprecv where they exist).

One test (a guest run is slow): while the ECU runs, the DTCs with their status bits, the
live slip, a clear and zero DTCs afterwards; after the run, summary.json still holds
every fault (the clear acts on the tester's view, not on the run's record).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dbc import kernel_isotp
from ecu import uds
from tests.helpers import edited
from tools.cli.uds import connect

pytestmark = pytest.mark.vcan

READY_S = 300.0  # a Python start in the TCG guest takes tens of seconds
RUN_S = 900.0


def _isotp_read(did: bytes) -> str:
    """ReadDataByIdentifier with can-utils (kernel ISO-TP): the response line isotprecv prints."""
    recv = subprocess.Popen(["isotprecv", "-s", "7E0", "-d", "7E8", "vcan0"], stdout=subprocess.PIPE, text=True)
    try:
        time.sleep(1.0)
        subprocess.run(["isotpsend", "-s", "7E0", "-d", "7E8", "vcan0"], input=did.hex(" ") + "\n", text=True,
                       check=True, timeout=60)  # fmt: skip
        assert recv.stdout is not None
        return recv.stdout.readline().strip()
    finally:
        recv.kill()
        recv.wait()


def test_a_tester_on_vcan0_reads_clears_and_rereads_dtcs_while_abs_bench_run_runs(tmp_path: Path) -> None:
    scenario = edited(tmp_path, "paper-fig5", {'end_time = "5 s"': 'end_time = "2 s"'})
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "tools.cli", "run", "--scenario", str(scenario), "--interface",
                             "socketcan", "--channel", "vcan0", "--mode", "lockstep", "--cmd-timeout", "60",
                             "--fault", "drop@100ms+20ms", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
    try:
        with connect("socketcan", "vcan0") as client:
            deadline = time.monotonic() + READY_S
            while True:
                try:
                    if client.get_number_of_dtc_by_status_mask(uds.CONFIRMED).service_data.dtc_count >= 2:
                        break
                except Exception:  # noqa: BLE001 - the ECU is not up yet: no answer
                    pass
                assert proc.poll() is None, "abs-bench run ended before the DTCs were read"
                assert time.monotonic() < deadline, "no DTC after the drop"
                time.sleep(0.2)
            dtcs = {d.id: d.status for d in client.get_dtc_by_status_mask(0xFF).service_data.dtcs}
            slip = client.read_data_by_identifier(0x0101).service_data.values[0x0101]
            line = _isotp_read(b"\x22\x01\x01") if kernel_isotp() and shutil.which("isotpsend") else ""
            client.clear_dtc(uds.ALL_DTCS)
            time.sleep(0.5)
            after = client.get_number_of_dtc_by_status_mask(0xFF).service_data.dtc_count
            running = proc.poll() is None
        timeout = dtcs[0xD01087]
        assert timeout.confirmed and timeout.pending and timeout.test_failed_since_last_clear
        assert dtcs[0xD01187].confirmed
        assert -0.3 < slip < 0.0
        if line:
            assert line.upper().startswith("62 01 01")
        assert after == 0
        assert running, "the run ended before the tester was done"
        proc.wait(RUN_S)
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(60)
    summary = json.loads((out / "summary.json").read_text())
    assert "WHEEL_SPEED_TIMEOUT" in json.dumps(summary)
