"""Chains over several CPU cores: forced host devices, and which of them a run's chains use.

XLA runs one CPU device's program on one core at a time, however many the machine has, so
the driver can only use a second core by splitting the chains over a second device. JAX has
one CPU device unless told otherwise before its backend starts (the
``--xla_force_host_platform_device_count`` flag, as ``numpyro.set_host_device_count`` sets
it). :func:`set_host_device_count` sets that flag; the ``valuewalk`` command calls it at its
entry with the cores the process may run on (a user's own ``XLA_FLAGS`` setting wins), and
the library never does.

:func:`chain_devices` gives the devices a run's chains are split over: as many of the local
devices as divide the number of chains evenly (4 chains on 2 devices: 2 each; 3 chains on 2: one
device), for kernels that map their chains one after another (``Kernel.chain_map =
"sequential"``, the refraction kernel), and for vmapped chains where the caller asks
(``split_vmapped``: continuous ValueWalk, whose network targets ran faster split). Other
vmapped chains (the tabular samplers') stay on the first device, where XLA already spreads a
batched program's larger operations over the cores, and split ran slower (both measured in
``benchmarks/RESULTS.md``, sections "devices" and "devices-larger").
``VALUEWALK_SPLIT_VMAPPED_CHAINS=1`` splits every run's vmapped chains (the benchmark sets it),
``=0`` none.

Each chain's draws depend on its own keys only, so they are the same on any number of devices
to rounding: the programs compile for the chains per device, their last bits can differ, and a
long run magnifies that as any change of arithmetic would (``tests/core/test_devices.py``).
"""

from __future__ import annotations

import os
import re

__all__ = [
    "DEVICE_COUNT_FLAG", "SPLIT_VMAPPED_VARIABLE", "usable_cores", "set_host_device_count",
    "chain_devices",
]

DEVICE_COUNT_FLAG = "--xla_force_host_platform_device_count"
SPLIT_VMAPPED_VARIABLE = "VALUEWALK_SPLIT_VMAPPED_CHAINS"


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity, e.g. under ``taskset``)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def set_host_device_count(count: int) -> bool:
    """Ask JAX for ``count`` CPU devices, by ``XLA_FLAGS``; it takes effect only if JAX's
    backend has not started yet in this process (call it before any JAX computation). Returns
    False, changing nothing, where ``XLA_FLAGS`` already sets a device count."""
    if count < 1:
        raise ValueError(f"a device count must be at least 1, got {count}")
    flags = os.environ.get("XLA_FLAGS", "")
    if re.search(re.escape(DEVICE_COUNT_FLAG) + r"\b", flags):
        return False
    os.environ["XLA_FLAGS"] = f"{flags} {DEVICE_COUNT_FLAG}={count}".strip()
    return True


def chain_devices(num_chains: int, chain_map: str = "sequential",
                  split_vmapped: bool = False) -> list:
    """The local devices ``num_chains`` chains are split over: the most that divide them evenly
    (the first device alone where only one does), for chains mapped ``sequential``-ly, and for
    vmapped ones where ``split_vmapped``; other vmapped chains get the first device alone.
    ``VALUEWALK_SPLIT_VMAPPED_CHAINS`` set to ``1`` or ``0`` overrides ``split_vmapped``."""
    import jax

    devices = jax.local_devices()
    split_vmapped = {"1": True, "0": False}.get(os.environ.get(SPLIT_VMAPPED_VARIABLE, ""),
                                                split_vmapped)
    if chain_map != "sequential" and not split_vmapped:
        return devices[:1]
    count = max(d for d in range(1, len(devices) + 1) if num_chains % d == 0)
    return devices[:count]
