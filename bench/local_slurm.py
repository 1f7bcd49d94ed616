"""A one-node SLURM on this machine: munge, slurmctld and slurmd with a generated slurm.conf.

`python -m bench.local_slurm [-- COMMAND ...]` starts it in a fresh folder, waits until
`sinfo` shows the node idle, runs COMMAND with `SLURM_CONF` set (without one: until
Ctrl-C), and stops everything it started. tests/test_slurm.py and `python -m bench slurm`
(the benchmark) use `LocalSlurm` directly.

The node has this machine's CPUs and 90 % of its memory. Its partitions:

| partition | for |
|---|---|
| `csc` (default) | the jobs of `csc extract --cluster slurm` |
| `short` | `MaxTime` 1 minute: a longer walltime pends (PartitionTimeLimit) and never starts |

It needs Debian's `slurm-wlm` and `munge` (`.ci/run` installs them where apt works) and
root: munged runs with `--force`, slurmd as root. Its own munge key, socket and ports make
it independent of any SLURM already on the machine; `LocalSlurm.unavailable()` says why it
cannot start (None: it can). Jobs run with `task/affinity`: a job's processes are bound to
its CPUs, as on a cluster that uses cgroups.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path

PROGRAMS = ("munged", "mungekey", "slurmctld", "slurmd", "sbatch", "squeue", "sinfo", "scancel")
PARTITION = "csc"
SHORT_PARTITION = "short"


def _program(name: str) -> str | None:
    return shutil.which(name) or shutil.which(name, path="/usr/sbin:/usr/bin")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def _memory_mb() -> int:
    with Path("/proc/meminfo").open(encoding="ascii") as f:
        kb = int(next(line for line in f if line.startswith("MemTotal")).split()[1])
    return int(kb / 1024 * 0.9)


class LocalSlurm:
    """A one-node SLURM cluster rooted in FOLDER; `env` is what its clients need."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.conf = folder / "slurm.conf"
        self.node = socket.gethostname().split(".")[0]
        self.cpus = len(os.sched_getaffinity(0))
        self.procs: list[subprocess.Popen[bytes]] = []
        self.env = {**os.environ, "SLURM_CONF": str(self.conf)}

    @staticmethod
    def unavailable() -> str | None:
        """Why a local SLURM cannot start here (None: it can)."""
        missing = [p for p in PROGRAMS if _program(p) is None]
        if missing:
            return f"no {', '.join(missing)} (Debian: apt-get install slurm-wlm munge)"
        if os.geteuid() != 0:
            return "not root (slurmd runs as root)"
        return None

    def _write_conf(self) -> None:
        f = self.folder
        for sub in ("state", "spool", "log", "run"):
            (f / sub).mkdir(parents=True, exist_ok=True)
        lines = [
            f"ClusterName=csc{os.getpid()}",
            f"SlurmctldHost={self.node}(127.0.0.1)",
            "SlurmUser=root",
            f"SlurmctldPort={_free_port()}",
            f"SlurmdPort={_free_port()}",
            "AuthType=auth/munge",
            f"AuthInfo=socket={f / 'munge.socket'}",
            f"StateSaveLocation={f / 'state'}",
            f"SlurmdSpoolDir={f / 'spool'}",
            f"SlurmctldPidFile={f / 'run' / 'slurmctld.pid'}",
            f"SlurmdPidFile={f / 'run' / 'slurmd.pid'}",
            f"SlurmctldLogFile={f / 'log' / 'slurmctld.log'}",
            f"SlurmdLogFile={f / 'log' / 'slurmd.log'}",
            "ProctrackType=proctrack/linuxproc",
            "TaskPlugin=task/affinity",
            "JobAcctGatherType=jobacct_gather/none",
            "SelectType=select/cons_tres",
            "SelectTypeParameters=CR_Core_Memory",
            "SchedulerType=sched/backfill",
            "ReturnToService=2",
            "MpiDefault=none",
            "KillWait=2",
            "MinJobAge=600",
            f"NodeName={self.node} NodeAddr=127.0.0.1 CPUs={self.cpus} "
            f"RealMemory={_memory_mb()} State=UNKNOWN",
            f"PartitionName={PARTITION} Nodes=ALL Default=YES MaxTime=INFINITE State=UP",
            f"PartitionName={SHORT_PARTITION} Nodes=ALL MaxTime=1 State=UP",
        ]
        self.conf.write_text("\n".join(lines) + "\n")

    def _start(self, *args: str) -> None:
        log = (self.folder / "log" / f"{Path(args[0]).name}.out").open("ab")
        self.procs.append(
            subprocess.Popen(args, env=self.env, stdout=log, stderr=subprocess.STDOUT)
        )

    def start(self, timeout_s: float = 60.0) -> None:
        """Start munged, slurmctld and slurmd (foreground processes of ours); wait until
        the node is idle, or raise RuntimeError with the daemons' logs' last lines."""
        self._write_conf()
        key, f = self.folder / "munge.key", self.folder
        subprocess.run([_program("mungekey") or "mungekey", "--create", "--keyfile", str(key)],
                       check=True, capture_output=True)  # fmt: skip
        key.chmod(0o400)
        self._start(
            _program("munged") or "munged", "--foreground", "--force",
            f"--socket={f / 'munge.socket'}", f"--key-file={key}",
            f"--pid-file={f / 'run' / 'munged.pid'}", f"--log-file={f / 'log' / 'munged.log'}",
            f"--seed-file={f / 'run' / 'munged.seed'}",
        )  # fmt: skip
        self._wait((f / "munge.socket").exists, timeout_s, "munged")
        self._start(_program("slurmctld") or "slurmctld", "-D", "-f", str(self.conf))
        self._start(_program("slurmd") or "slurmd", "-D", "-f", str(self.conf))
        self._wait(lambda: self.node_state() == "idle", timeout_s, "the node to be idle")

    def _wait(self, ready: object, timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if callable(ready) and ready():
                return
            if any(p.poll() is not None for p in self.procs):
                break
            time.sleep(0.2)
        logs = "\n".join(
            f"{p.name}: {p.read_text(errors='replace')[-600:]}"
            for p in sorted((self.folder / "log").glob("*"))
        )
        self.stop()
        raise RuntimeError(f"local SLURM: waited {timeout_s:g} s for {what}\n{logs}")

    def node_state(self) -> str:
        """`sinfo`'s state of the node ('' when slurmctld does not answer yet)."""
        done = self.run("sinfo", "-h", "-N", "-o", "%T", check=False)
        return done.stdout.strip().split("\n")[0].rstrip("*") if done.returncode == 0 else ""

    def run(self, *args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
        """A SLURM client command against this cluster."""
        return subprocess.run(
            [_program(args[0]) or args[0], *args[1:]],
            env=self.env, capture_output=True, text=True, timeout=30, check=check,
        )  # fmt: skip

    def jobs(self) -> list[str]:
        """The ids of the jobs queued or running."""
        done = self.run("squeue", "-h", "-o", "%i", check=False)
        return done.stdout.split() if done.returncode == 0 else []

    def stop(self) -> None:
        """Cancel every job, then stop the daemons (idempotent)."""
        if self.procs and all(p.poll() is None for p in self.procs[:2]):
            jobs = self.jobs()
            if jobs:
                self.run("scancel", *jobs, check=False)
                deadline = time.monotonic() + 15
                while self.jobs() and time.monotonic() < deadline:
                    time.sleep(0.2)
        for proc in reversed(self.procs):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in self.procs:
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self.procs = []


@contextmanager
def local_slurm(folder: Path | None = None) -> Iterator[LocalSlurm]:
    """A started LocalSlurm in FOLDER (default: a temporary folder), stopped on exit."""
    with tempfile.TemporaryDirectory(prefix="csc-slurm-") as tmp:
        slurm = LocalSlurm(folder or Path(tmp))
        slurm.start()
        try:
            yield slurm
        finally:
            slurm.stop()


def main(argv: Sequence[str]) -> int:
    """Start a local SLURM, run ARGV (after `--`) in it or wait for Ctrl-C, stop it."""
    reason = LocalSlurm.unavailable()
    if reason is not None:
        print(f"bench.local_slurm: cannot start a local SLURM: {reason}", file=sys.stderr)
        return 1
    command = list(argv[1:] if argv[:1] == ["--"] else argv)
    with local_slurm() as slurm:
        print(f"local SLURM up: SLURM_CONF={slurm.conf}", file=sys.stderr)
        if command:
            return subprocess.run(command, env=slurm.env, check=False).returncode
        with suppress(KeyboardInterrupt):
            signal.pause()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
