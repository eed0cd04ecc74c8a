"""The local Ray cluster of a run without ``--ray-address``, kept by a process that ends it
when the skelpipe process that started it dies (even by SIGKILL). Imports nothing of skelpipe.

Ray fate-shares the daemons it starts (gcs_server, raylet, ...) with the process that calls
``ray.init``, but not what the raylet starts: after a SIGKILL of that process its agents wait a
minute on the dead GCS before they exit, and a rank's forked processes run on. So the driver
starts this keeper (``python -m skelpipe.execution.ray_local NUM_CPUS FD``, in a session of its
own, stdin a pipe from the driver): it makes itself a child subreaper (every orphan of the
cluster becomes its child), starts the cluster with ``ray.init``, writes the GCS address to
``FD`` and reads stdin. ``stop`` (the driver is done) shuts Ray down gracefully; end of file
without it (the driver died) does not wait; either way it then SIGKILLs and reaps every process
left under it and exits.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys

_PR_SET_CHILD_SUBREAPER = 36


def _descendants(root: int) -> list[int]:
    """Every process under ``root`` (from /proc)."""
    parents: dict[int, list[int]] = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/stat") as fh:
                    ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            parents.setdefault(ppid, []).append(int(name))
    out, todo = [], [root]
    while todo:
        kids = parents.get(todo.pop(), [])
        out += kids
        todo += kids
    return out


def end_all() -> None:
    """SIGKILL every process under this one and reap them, until none is left (a process forked
    meanwhile is caught on the next round; orphans re-parent here)."""
    while True:
        for pid in _descendants(os.getpid()):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        try:
            os.wait()
        except ChildProcessError:
            return


def main(num_cpus: int, address_fd: int) -> None:
    if ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_CHILD_SUBREAPER)")
    os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"  # listen on 127.0.0.1 only (Ray's own switch)
    import ray
    import ray._private.ray_constants as ray_constants

    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        info = ray.init(address="local", num_cpus=num_cpus, include_dashboard=False, log_to_driver=False,
                        _node_ip_address="127.0.0.1")
        with os.fdopen(address_fd, "w") as out:
            out.write(info.address_info["gcs_address"] + "\n")
        if sys.stdin.readline().strip() == "stop":
            ray.shutdown()
    finally:
        end_all()


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]))
