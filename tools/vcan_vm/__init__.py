"""Real SocketCAN where the host kernel has none: run a command in a QEMU guest with vcan0 up.

The recipe was found by trial on a machine whose kernel has no CAN; README.md here says
what it needs and what it costs. Modules, one idea each:
``kernel`` (fetch Debian's kernel), ``modules`` (load order), ``initscript`` (the guest's
/init), ``initramfs`` (build + cache), ``job`` (the command's script and status on the
shared root), ``console`` (filter the serial output), ``guest`` (boot QEMU), ``prereqs``
(what the host needs), ``host`` (vcan0 on the host itself).
"""

from .cache import CACHE_ENV, cache_dir
from .guest import TIMEOUT_STATUS, run_in_guest
from .host import SETUP_COMMANDS, bring_up_vcan0, vcan0_creatable, vcan0_status
from .modules import DEFAULT_MODULES
from .prereqs import INSTALL_LINE, available

__all__ = [
    "CACHE_ENV",
    "DEFAULT_MODULES",
    "INSTALL_LINE",
    "SETUP_COMMANDS",
    "TIMEOUT_STATUS",
    "available",
    "bring_up_vcan0",
    "cache_dir",
    "run_in_guest",
    "vcan0_creatable",
    "vcan0_status",
]
