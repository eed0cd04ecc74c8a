"""A real one-node Slurm cluster (Debian's slurm-wlm and munge) for the tests, on 127.0.0.1.

:func:`start` writes a ``slurm.conf`` under a private folder, starts ``munged``, ``slurmctld``
and ``slurmd`` (their pids are kept), waits until the node is idle and returns the cluster;
:meth:`SlurmCluster.stop` ends exactly those processes. :func:`unavailable` says why not, when
the packages are missing or this is not root (the daemons need it).
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

DAEMONS = ("munged", "slurmctld", "slurmd", "sbatch", "squeue")


def unavailable() -> str | None:
    """Why a local Slurm cluster cannot run here, or None."""
    missing = [d for d in DAEMONS if shutil.which(d) is None and not Path(f"/usr/sbin/{d}").exists()]
    if missing:
        return f"Slurm not installed ({', '.join(missing)} missing): apt-get install slurmctld slurmd slurm-client munge"
    if os.geteuid() != 0:
        return "a local Slurm cluster needs root (slurmd)"
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class SlurmCluster:
    folder: Path
    conf: Path
    pids: list[int] = field(default_factory=list)

    @property
    def env(self) -> dict[str, str]:
        return {"SLURM_CONF": str(self.conf)}

    def squeue_empty(self) -> bool:
        out = subprocess.run(["squeue", "-h"], env=os.environ | self.env, capture_output=True, text=True)
        return out.returncode == 0 and not out.stdout.strip()

    def wait_idle(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.squeue_empty():
                return
            time.sleep(1)
        raise TimeoutError(f"Slurm jobs still queued after {timeout_s} s")

    def stop(self) -> None:
        for pid in reversed(self.pids):
            try:
                os.kill(pid, signal.SIGTERM)
            except ProcessLookupError:
                continue
            for _ in range(100):
                try:
                    os.kill(pid, 0)
                except ProcessLookupError:
                    break
                time.sleep(0.05)
            else:
                os.kill(pid, signal.SIGKILL)
        self.pids.clear()


def _read_pid(path: Path, timeout_s: float = 20) -> int:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.is_file() and path.read_text().strip():
            return int(path.read_text().split()[0])
        time.sleep(0.1)
    raise RuntimeError(f"{path.name}: the daemon did not start")


def start(folder: Path) -> SlurmCluster:
    """Configure and start the cluster in ``folder`` (node ``hostname -s`` at 127.0.0.1, 2 CPUs)."""
    folder.mkdir(parents=True, exist_ok=True)
    for sub in ("state", "spool", "munge"):
        (folder / sub).mkdir(exist_ok=True)
    host = socket.gethostname().split(".")[0]
    cpus = len(os.sched_getaffinity(0))
    conf = folder / "slurm.conf"
    conf.write_text("\n".join([
        "ClusterName=skelpipe-test", f"SlurmctldHost={host}(127.0.0.1)", "SlurmUser=root", "SlurmdUser=root",
        f"SlurmctldPort={_free_port()}", f"SlurmdPort={_free_port()}", "AuthType=auth/munge",
        f"StateSaveLocation={folder / 'state'}", f"SlurmdSpoolDir={folder / 'spool'}",
        f"SlurmctldPidFile={folder / 'slurmctld.pid'}", f"SlurmdPidFile={folder / 'slurmd.pid'}",
        f"SlurmctldLogFile={folder / 'slurmctld.log'}", f"SlurmdLogFile={folder / 'slurmd.log'}",
        "ProctrackType=proctrack/linuxproc", "TaskPlugin=task/none", "SelectType=select/cons_tres",
        "SelectTypeParameters=CR_CPU", "JobAcctGatherType=jobacct_gather/none",
        "AccountingStorageType=accounting_storage/none", "MpiDefault=none", "ReturnToService=2",
        "SchedulerType=sched/builtin", "MinJobAge=2",
        f"NodeName={host} NodeAddr=127.0.0.1 CPUs={cpus} RealMemory=4096 State=UNKNOWN",
        "PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP", ""]))
    cluster = SlurmCluster(folder, conf)
    env = os.environ | cluster.env
    try:
        socket_path = folder / "munge" / "munge.socket"
        subprocess.run(["munged", "--force", f"--socket={socket_path}", f"--pid-file={folder / 'munged.pid'}",
                        f"--log-file={folder / 'munged.log'}", f"--seed-file={folder / 'munge.seed'}"],
                       check=True, env=env, capture_output=True)
        cluster.pids.append(_read_pid(folder / "munged.pid"))
        # slurm finds munge through its default socket unless told: point the config at ours
        with conf.open("a") as fh:
            fh.write(f"AuthInfo=socket={socket_path}\n")
        subprocess.run(["slurmctld", "-f", str(conf)], check=True, env=env, capture_output=True)
        cluster.pids.append(_read_pid(folder / "slurmctld.pid"))
        subprocess.run(["slurmd", "-f", str(conf)], check=True, env=env, capture_output=True)
        cluster.pids.append(_read_pid(folder / "slurmd.pid"))
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            out = subprocess.run(["sinfo", "-h", "-o", "%T"], env=env, capture_output=True, text=True)
            if out.stdout.strip().startswith("idle"):
                return cluster
            time.sleep(0.5)
        raise RuntimeError(f"the Slurm node did not become idle: {out.stdout.strip()} {out.stderr.strip()}")
    except BaseException:
        cluster.stop()
        raise
