"""A one-node SLURM on 127.0.0.1 for tests/batch/test_slurm.py.

Starts munged, slurmctld and slurmd from Debian's slurm-wlm (22.05) and munge with a
key, a slurm.conf and every state, spool, pid and log file in one temporary folder, on
free loopback ports, and stops every process it started (jobs first: slurmstepd
outlives slurmd).  Installs the two packages with apt-get when they are missing.

    python tests/slurm_local.py start      # prints the folder; export SLURM_CONF=...
    python tests/slurm_local.py stop DIR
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
from pathlib import Path

PROGRAMS = ("munged", "mungekey", "slurmctld", "slurmd", "sbatch", "srun", "squeue",
            "scontrol", "scancel", "sinfo")


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the process that started it dies."""
    import ctypes
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG


class SlurmError(RuntimeError):
    """SLURM could not be installed or started (the message says why)."""


def ensure_installed() -> None:
    """apt-get install slurm-wlm munge when any of their programs is missing."""
    if all(shutil.which(p) for p in PROGRAMS):
        return
    if os.geteuid() != 0:
        raise SlurmError("slurm-wlm and munge are not installed and this is not root: "
                         "apt-get install -y slurm-wlm munge")
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    for cmd in (["apt-get", "update", "-qq"],
                ["apt-get", "install", "-y", "-qq", "slurm-wlm", "munge"]):
        r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
        if r.returncode != 0:
            raise SlurmError(f"{' '.join(cmd)} failed ({r.returncode}): {r.stderr[-2000:]}")
    missing = [p for p in PROGRAMS if not shutil.which(p)]
    if missing:
        raise SlurmError(f"installed slurm-wlm and munge but {missing} are still missing")


def _free_ports(n: int) -> list[int]:
    socks = []
    for _ in range(n):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        socks.append(s)
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


CONF = """\
ClusterName=pyflowtest
FirstJobId={first_job_id}
SlurmctldHost={host}(127.0.0.1)
SlurmctldPort={ctld_port}
SlurmdPort={slurmd_port}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket={d}/munge.socket
StateSaveLocation={d}/state
SlurmdSpoolDir={d}/spool
SlurmctldPidFile={d}/slurmctld.pid
SlurmdPidFile={d}/slurmd.pid
SlurmctldLogFile={d}/slurmctld.log
SlurmdLogFile={d}/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
SwitchType=switch/none
SchedulerType=sched/builtin
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
# {cpus} CPUs on the 2-core machine: two 2-task jobs at once (a refused second job)
SlurmdParameters=config_overrides
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
MailProg=/bin/true
ReturnToService=2
MinJobAge=3600
KillWait=5
NodeName={host} NodeAddr=127.0.0.1 CPUs={cpus} State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
"""


class LocalSlurm:
    def __init__(self, cpus: int = 4, first_job_id: int | None = None, tied: bool = True):
        self.cpus = cpus
        self.tied = tied             # the daemons die with this process, even on SIGKILL
        # job ids unique across clusters: srun --mpi=pmi2 names the job "JOBID.STEP" and
        # MPICH names its /dev/shm segment after it, so a segment left by a killed job of
        # an earlier cluster with the same id breaks MPI_Init ("Message truncated")
        self.first_job_id = first_job_id or 1000 + (time.time_ns() // 1000) % 60_000_000
        self.dir: Path | None = None
        self.procs: dict[str, subprocess.Popen] = {}
        self.host = socket.gethostname().split(".")[0]

    @property
    def env(self) -> dict:
        """The environment for SLURM's commands (no variables of an outer job)."""
        env = {k: v for k, v in os.environ.items()
               if not k.startswith(("SLURM_", "SBATCH_", "SRUN_", "PMI_", "PMIX_", "OMPI_"))}
        env["SLURM_CONF"] = str(self.dir / "slurm.conf")
        return env

    def run(self, *cmd, timeout=60, check=True) -> subprocess.CompletedProcess:
        r = subprocess.run(cmd, env=self.env, capture_output=True, text=True, timeout=timeout)
        if check and r.returncode != 0:
            raise SlurmError(f"{' '.join(cmd)}: exit {r.returncode}: {r.stderr.strip()}")
        return r

    def _spawn(self, name: str, cmd: list[str]) -> None:
        log = open(self.dir / f"{name}.out", "w")
        self.procs[name] = subprocess.Popen(cmd, env=self.env, stdout=log,
                                            stderr=subprocess.STDOUT,
                                            start_new_session=True,
                                            preexec_fn=_die_with_parent if self.tied else None)
        log.close()

    def _wait(self, what: str, ok, timeout: float) -> None:
        t0 = time.time()
        while time.time() - t0 < timeout:
            for name, p in self.procs.items():
                if p.poll() is not None:
                    raise SlurmError(f"{name} exited with {p.returncode} while waiting for "
                                     f"{what}:\n{self.logs()}")
            if ok():
                return
            time.sleep(0.2)
        raise SlurmError(f"timed out after {timeout:.0f} s waiting for {what}:\n{self.logs()}")

    def logs(self, tail: int = 15) -> str:
        out = []
        for f in sorted(self.dir.glob("*.out")) + sorted(self.dir.glob("*.log")):
            lines = f.read_text(errors="replace").splitlines()[-tail:]
            out.append(f"--- {f.name}\n" + "\n".join(lines))
        return "\n".join(out)

    def start(self) -> "LocalSlurm":
        ensure_installed()
        # munged wants every folder above its socket searchable by all: not pytest's tmp
        self.dir = Path(tempfile.mkdtemp(prefix="pyflow-slurm-"))
        self.dir.chmod(0o755)
        d = self.dir
        for sub in ("state", "spool"):
            (d / sub).mkdir()
        self.run("mungekey", "--create", f"--keyfile={d}/munge.key")
        self._spawn("munged", ["munged", "-F", f"--key-file={d}/munge.key",
                               f"--socket={d}/munge.socket", f"--pid-file={d}/munged.pid",
                               f"--log-file={d}/munged.log", f"--seed-file={d}/munged.seed"])
        self._wait("munged", lambda: (d / "munge.socket").exists(), 30)
        ctld_port, slurmd_port = _free_ports(2)
        (d / "slurm.conf").write_text(CONF.format(host=self.host, d=d, cpus=self.cpus,
                                                  first_job_id=self.first_job_id,
                                                  ctld_port=ctld_port,
                                                  slurmd_port=slurmd_port))
        self._spawn("slurmctld", ["slurmctld", "-D", "-f", str(d / "slurm.conf")])
        self._wait("slurmctld", lambda: "UP" in self.run("scontrol", "ping",
                                                          check=False).stdout, 60)
        self._spawn("slurmd", ["slurmd", "-D", "-f", str(d / "slurm.conf"), "-N", self.host])
        self._wait("slurmd (node idle)", lambda: self.run(
            "sinfo", "-h", "-o", "%T", check=False).stdout.strip() == "idle", 60)
        return self

    def job(self, job_id: str) -> dict:
        """scontrol's fields of a job (JobState, ExitCode, ...)."""
        out = self.run("scontrol", "show", "job", "-o", str(job_id)).stdout
        return dict(kv.split("=", 1) for kv in out.split() if "=" in kv)

    def _cancel_jobs(self) -> None:
        r = self.run("squeue", "-h", "-o", "%i", check=False)
        ids = r.stdout.split()
        if ids:
            self.run("scancel", "--full", *ids, check=False)
        t0 = time.time()
        while time.time() - t0 < 30:
            if not self.run("squeue", "-h", "-o", "%i", check=False).stdout.split():
                break
            time.sleep(0.5)
        # whatever the jobs left (they are this slurmd's: its job steps' processes)
        pids = self.run("scontrol", "listpids", check=False).stdout.split()[5:]
        for tok in pids[::5]:
            if tok.isdigit() and int(tok) > 1:
                try:
                    os.kill(int(tok), signal.SIGKILL)
                except OSError:
                    pass

    def stop(self, remove: bool = True) -> None:
        """Cancel every job, stop slurmd, slurmctld and munged (each by its pid)."""
        if self.dir is None:
            return
        try:
            if "slurmd" in self.procs and self.procs["slurmd"].poll() is None:
                self._cancel_jobs()
        except (SlurmError, subprocess.SubprocessError, OSError):
            pass
        finally:
            for name in ("slurmd", "slurmctld", "munged"):
                p = self.procs.pop(name, None)
                if p is None or p.poll() is not None:
                    continue
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(timeout=15)
            if remove:
                shutil.rmtree(self.dir, ignore_errors=True)


def main(argv) -> int:
    if argv[:1] == ["start"]:
        c = LocalSlurm(tied=False).start()
        print(c.dir)
        print(f"export SLURM_CONF={c.dir}/slurm.conf", file=sys.stderr)
        for p in c.procs.values():          # leave them running for the caller
            p.returncode = 0
        return 0
    if len(argv) == 2 and argv[0] == "stop":
        d = Path(argv[1])
        env = dict(os.environ, SLURM_CONF=str(d / "slurm.conf"))
        ids = subprocess.run(["squeue", "-h", "-o", "%i"], env=env, capture_output=True,
                             text=True).stdout.split()
        if ids:
            subprocess.run(["scancel", "--full", *ids], env=env)
            time.sleep(6)
        for pidfile in ("slurmd.pid", "slurmctld.pid", "munged.pid"):
            f = d / pidfile
            if f.exists():
                try:
                    os.kill(int(f.read_text().split()[0]), signal.SIGTERM)
                except (OSError, ValueError):
                    pass
        return 0
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
