"""What the machine allows this process: the memory it can still use.

Read from the OS (``/proc/meminfo``, the cgroup's limit, ``RLIMIT_AS``), so it lives in ``io``;
:mod:`evgrid.memory` compares it with a run's estimate.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["available_memory"]


def _read_int(path: Path) -> int | None:
    try:
        text = path.read_text().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def _meminfo_available() -> int | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def _cgroup_room() -> int | None:
    """What the process's cgroup still allows (v2 ``memory.max``, or v1's limit)."""
    rooms = []
    v2 = Path("/sys/fs/cgroup")
    limit, used = _read_int(v2 / "memory.max"), _read_int(v2 / "memory.current")
    if limit is not None and used is not None:
        rooms.append(limit - used)
    v1 = v2 / "memory"
    limit, used = _read_int(v1 / "memory.limit_in_bytes"), _read_int(v1 / "memory.usage_in_bytes")
    if limit is not None and used is not None and limit < 1 << 60:
        rooms.append(limit - used)
    return min(rooms) if rooms else None


def _address_space_room() -> int | None:
    try:
        import resource
    except ImportError:  # pragma: no cover - not POSIX
        return None
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    return None if soft == resource.RLIM_INFINITY else int(soft)


def available_memory() -> int | None:
    """Bytes of memory this process can still allocate, or None where the OS does not say.

    The smallest of the kernel's ``MemAvailable``, the room left under the cgroup's limit
    (containers, systemd units) and the address-space limit (``ulimit -v``).
    """
    candidates = [v for v in (_meminfo_available(), _cgroup_room(), _address_space_room())
                  if v is not None]
    if not candidates and hasattr(os, "sysconf"):
        try:
            return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (ValueError, OSError):
            return None
    return max(0, min(candidates)) if candidates else None
