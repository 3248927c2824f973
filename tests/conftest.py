"""The ``vcan`` marker: such a test runs only where vcan0 is up and can-utils is installed.

Elsewhere it is skipped, with one line saying why, unless ``ABS_BENCH_REQUIRE_VCAN=1``
(CI, and ``make test-vcan`` in the QEMU guest): then a test that cannot run is a failure.

At the session's start, the mypyc build (``tools/native.py``): a stale one is one warning
line; under ``ABS_BENCH_REQUIRE_NATIVE=1`` a missing or stale one, and under
``ABS_BENCH_PURE=1`` a compiled module, ends the session with one line.
"""

from __future__ import annotations

import os
import shutil

import pytest

from tools import native

REQUIRE_ENV = "ABS_BENCH_REQUIRE_VCAN"
CAN_UTILS = ("candump", "cansend", "cangen", "canplayer")
_WHY = pytest.StashKey[str | None]()  # vcan_missing(), asked once per session


def vcan_missing() -> str | None:
    """Why the vcan tests cannot run on this machine, or None when they can."""
    from tools.vcan_vm import vcan0_status  # only when a vcan test is selected

    up, why = vcan0_status()
    if not up:
        return f"{why}; `make test-vcan` runs these tests in a QEMU guest"
    missing = [tool for tool in CAN_UTILS if shutil.which(tool) is None]
    if missing:
        return f"can-utils not installed ({', '.join(missing)} missing): apt-get install can-utils"
    return None


def pytest_sessionstart(session: pytest.Session) -> None:
    line, fatal = native.verdict(native.survey())
    if line is None:
        return
    if fatal:
        raise pytest.UsageError(line)  # one line, exit status 4; pytest.exit prints it twice
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:  # not captured, unlike a print here
        reporter.write_line(f"warning: {line}", yellow=True)


@pytest.hookimpl(tryfirst=True)  # before the module's fixtures start any process
def pytest_runtest_setup(item: pytest.Item) -> None:
    if item.get_closest_marker("vcan") is None:
        return
    stash = item.config.stash
    if _WHY not in stash:
        stash[_WHY] = vcan_missing()
    why = stash[_WHY]
    if why is None:
        return
    if os.environ.get(REQUIRE_ENV) == "1":
        pytest.fail(f"{REQUIRE_ENV}=1 but {why}", pytrace=False)
    pytest.skip(why)  # raised here, not by a mark: -ra prints one line for all of them
