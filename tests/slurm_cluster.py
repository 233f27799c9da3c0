"""A real single-node SLURM cluster for the test suite (issue 7).

`SlurmCluster` brings up munged, slurmctld and slurmd from Debian's packages on this machine, with
every piece of state (config, munge key and socket, spool, logs, pid files) under one private
directory, and tears them down again. It needs root (the daemons run as root, munged as the
`munge` user). Nothing here touches /etc/slurm, /etc/munge or /run/munge: clients find this cluster
through `SLURM_CONF` (see `SlurmCluster.env`), and the munge socket is named in slurm.conf.

Known to work on a 2-core Debian 12 VM with slurm-wlm 22.05 and munge 0.5.15:
proctrack/linuxproc + task/none (no cgroups needed), select/cons_tres with CR_Core, accounting off.
With accounting off `sacct` cannot report job states, so the Snakemake executor must query `squeue`
(`slurm-status-command: squeue` in profiles/slurm), which sees finished jobs for `MinJobAge` seconds.

Usage::

    cluster = SlurmCluster.create()   # installs the packages if missing
    try:
        cluster.start()               # raises SlurmStartError (with the daemon logs) on failure
        subprocess.run(["sbatch", ...], env=cluster.env())
    finally:
        cluster.stop()

Run `python tests/slurm_cluster.py` to bring a cluster up by hand (Ctrl-C tears it down).
"""

from __future__ import annotations

import os
import pwd
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

#: Debian packages the cluster needs (slurm-wlm is only a metapackage over the first three, and its
#: Recommends pull in ~40 plugin packages nobody here uses).
PACKAGES = ("slurmctld", "slurmd", "slurm-client", "munge")
DAEMONS = ("munged", "slurmctld", "slurmd")
CLIENTS = ("sbatch", "srun", "salloc", "squeue", "scancel", "sinfo", "scontrol", "sacct")
#: Finished jobs stay visible to `squeue` this long; the executor's squeue status command relies on it
#: (the plugin falls back to sacct when MinJobAge < 3 x its first status-check delay).
MIN_JOB_AGE_S = 7200


class SlurmStartError(RuntimeError):
    """Bringing the cluster up failed; the message carries the daemons' logs."""


def _run(cmd: list[str], timeout: float = 60, env: dict | None = None, check: bool = True):
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env, check=check)


def missing_binaries() -> list[str]:
    return [
        b
        for b in ("munged", "mungekey", "slurmctld", "slurmd", "sbatch", "squeue", "scancel")
        if shutil.which(b) is None and not Path("/usr/sbin", b).exists()
    ]


def ensure_installed(timeout: float = 900) -> str:
    """Install slurm/munge from the Debian archive when missing. Returns what was done.

    Raises SlurmStartError (with apt's output) if the install fails or we are not root.
    """
    missing = missing_binaries()
    if not missing:
        return "already installed"
    if os.geteuid() != 0:
        raise SlurmStartError(
            f"SLURM binaries missing ({', '.join(missing)}) and not root: cannot install {' '.join(PACKAGES)}"
        )
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    log = []
    # Debian's way to keep package scripts from starting the system munge/slurm services: a
    # policy-rc.d that says "no" (Docker-style images already have one; then it is left alone).
    policy = Path("/usr/sbin/policy-rc.d")
    own_policy = not policy.exists()
    if own_policy:
        policy.write_text("#!/bin/sh\n# tests/slurm_cluster.py: no service starts during its install\nexit 101\n")
        policy.chmod(0o755)
    try:
        for cmd in (
            ["apt-get", "update", "-q"],
            ["apt-get", "install", "-y", "-q", "--no-install-recommends", *PACKAGES],
        ):
            p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
            log.append(f"$ {' '.join(cmd)}  (rc={p.returncode})\n{p.stdout[-4000:]}{p.stderr[-4000:]}")
            if p.returncode != 0:
                raise SlurmStartError("installing SLURM failed:\n" + "\n".join(log))
    finally:
        if own_policy:
            policy.unlink(missing_ok=True)
    still = missing_binaries()
    if still:
        raise SlurmStartError(f"still missing after install: {still}\n" + "\n".join(log))
    return f"installed {' '.join(PACKAGES)}"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _available_memory_mb() -> int:
    info = {}
    for line in Path("/proc/meminfo").read_text().splitlines():
        key, value = line.split(":", 1)
        info[key] = int(value.split()[0])  # kB
    return int(info.get("MemAvailable", info["MemTotal"]) / 1024 * 0.9)


@dataclass
class SlurmCluster:
    root: Path
    nodename: str = field(default_factory=lambda: socket.gethostname().split(".")[0])
    cpus: int = field(default_factory=lambda: os.cpu_count() or 1)
    real_memory_mb: int = field(default_factory=_available_memory_mb)
    #: the partition the tests submit to; it is NOT the default one ("batch"), so a job that lands
    #: in it proves the profile passed the partition from HEXPIPE_SLURM_PARTITION
    partition: str = "hexpipe"
    procs: dict[str, subprocess.Popen] = field(default_factory=dict)
    started_pids: dict[str, int] = field(default_factory=dict)

    # ------------------------------------------------------------------ set-up
    @classmethod
    def create(cls, install: bool = True, **kw) -> SlurmCluster:
        """A fresh cluster directory under the system temp dir (world-traversable, so munged can
        reach its own 0700 sub-directory; pytest's tmp dirs are 0700 all the way up)."""
        if install:
            ensure_installed()
        root = Path(tempfile.mkdtemp(prefix="hexpipe-slurm-"))
        root.chmod(0o755)
        return cls(root=root, **kw)

    @property
    def conf(self) -> Path:
        return self.root / "etc" / "slurm.conf"

    @property
    def munge_dir(self) -> Path:
        return self.root / "munge"

    @property
    def munge_socket(self) -> Path:
        return self.munge_dir / "munge.socket.2"

    @property
    def log_dir(self) -> Path:
        return self.root / "log"

    @property
    def bin_dir(self) -> Path:
        return self.root / "bin"

    def env(self, base: dict | None = None) -> dict:
        """Environment for any SLURM client (sbatch, squeue, snakemake's executor) to reach us.

        SLURM_CONF alone is not enough: snakemake-executor-plugin-slurm-jobstep (0.6.1) strips every
        SLURM_* variable but a few job ids before it calls `srun` inside the job, so that srun would
        look for /etc/slurm/slurm.conf. PATH survives, so bin/ holds wrappers for the client
        commands that pin SLURM_CONF to this cluster (nothing is written outside self.root).
        """
        env = dict(os.environ if base is None else base)
        env["SLURM_CONF"] = str(self.conf)
        env["PATH"] = f"{self.bin_dir}{os.pathsep}{env.get('PATH', os.defpath)}"
        # leftovers of an enclosing allocation would confuse sbatch/srun
        for k in [k for k in env if k.startswith(("SLURM_JOB", "SLURM_STEP", "SBATCH_", "SRUN_"))]:
            del env[k]
        return env

    def _write_config(self) -> None:
        for sub in ("etc", "spool/ctld", "spool/d", "log", "run"):
            (self.root / sub).mkdir(parents=True, exist_ok=True)
        munge = pwd.getpwnam("munge")
        self.munge_dir.mkdir(exist_ok=True)
        self.munge_dir.chmod(0o755)  # munged: the socket directory must be executable by all
        os.chown(self.munge_dir, munge.pw_uid, munge.pw_gid)
        key = self.munge_dir / "munge.key"
        _run(["mungekey", "--create", f"--keyfile={key}", "--force"])
        os.chown(key, munge.pw_uid, munge.pw_gid)
        key.chmod(0o400)

        r = self.root
        ctld_port, d_port = _free_port(), _free_port()
        while d_port == ctld_port:
            d_port = _free_port()
        self.conf.write_text(f"""\
# generated by tests/slurm_cluster.py - a throwaway single-node cluster
ClusterName=hexpipe-test
SlurmctldHost={self.nodename}(127.0.0.1)
SlurmctldPort={ctld_port}
SlurmdPort={d_port}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket={self.munge_socket}
StateSaveLocation={r}/spool/ctld
SlurmdSpoolDir={r}/spool/d
SlurmctldPidFile={r}/run/slurmctld.pid
SlurmdPidFile={r}/run/slurmd.pid
SlurmctldLogFile={r}/log/slurmctld.log
SlurmdLogFile={r}/log/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
SwitchType=switch/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
ReturnToService=2
MailProg=/bin/true
MinJobAge={MIN_JOB_AGE_S}
KillWait=5
InactiveLimit=0
SlurmctldTimeout=30
SlurmdTimeout=60
NodeName={self.nodename} NodeAddr=127.0.0.1 CPUs={self.cpus} RealMemory={self.real_memory_mb} State=UNKNOWN
PartitionName=batch Nodes={self.nodename} Default=YES MaxTime=INFINITE State=UP
PartitionName={self.partition} Nodes={self.nodename} Default=NO MaxTime=INFINITE State=UP
""")

    def _write_client_wrappers(self) -> None:
        self.bin_dir.mkdir(exist_ok=True)
        for tool in CLIENTS:
            real = shutil.which(tool, path="/usr/bin:/usr/sbin:/bin:/sbin") or f"/usr/bin/{tool}"
            wrapper = self.bin_dir / tool
            wrapper.write_text(f'#!/bin/sh\nSLURM_CONF="{self.conf}" exec {real} "$@"\n')
            wrapper.chmod(0o755)

    def _spawn(self, name: str, cmd: list[str], **kw) -> None:
        out = open(self.log_dir / f"{name}.stderr", "ab")
        p = subprocess.Popen(
            cmd,
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=self.env(),
            start_new_session=True,
            **kw,
        )
        out.close()
        self.procs[name] = p
        self.started_pids[name] = p.pid

    def start(self, timeout: float = 90) -> None:
        """Start munged, slurmctld, slurmd (all in the foreground, children of this process) and wait
        until the node is idle. Any failure stops what was started and raises SlurmStartError
        with the daemon logs."""
        try:
            self._write_config()
            self._write_client_wrappers()
            m = self.munge_dir
            self._spawn(
                "munged",
                [
                    "munged",
                    "--foreground",
                    f"--socket={self.munge_socket}",
                    f"--key-file={m / 'munge.key'}",
                    f"--pid-file={m / 'munged.pid'}",
                    f"--seed-file={m / 'munged.seed'}",
                    f"--log-file={m / 'munged.log'}",
                ],
                user="munge",
                group="munge",
                extra_groups=[],
            )
            self._wait(lambda: self.munge_socket.exists(), 20, "munged socket")
            self._check_alive()
            p = _run(["munge", "-n", f"--socket={self.munge_socket}"], check=False)
            if p.returncode != 0:
                raise SlurmStartError(f"munge credential test failed: {p.stderr}")
            self._spawn("slurmctld", ["slurmctld", "-D", "-f", str(self.conf)])
            self._wait(
                lambda: _run(["scontrol", "ping"], env=self.env(), check=False).stdout.count("UP") > 0,
                30,
                "slurmctld to answer `scontrol ping`",
            )
            self._spawn("slurmd", ["slurmd", "-D", "-f", str(self.conf), "-N", self.nodename])
            self._wait(self._node_idle, timeout, f"node {self.nodename} to become idle")
        except BaseException as exc:
            report = self._diagnose() + self.logs()
            self.stop()
            if isinstance(exc, SlurmStartError):
                raise SlurmStartError(f"{exc}\n\n{report}") from None
            raise SlurmStartError(f"{type(exc).__name__}: {exc}\n\n{report}") from exc

    def _check_alive(self) -> None:
        for name, p in self.procs.items():
            if p.poll() is not None:
                raise SlurmStartError(f"{name} exited with code {p.returncode}")

    def _wait(self, cond, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self._check_alive()
            try:
                if cond():
                    return
            except (subprocess.SubprocessError, OSError):
                pass
            time.sleep(0.3)
        raise SlurmStartError(f"timed out after {timeout:.0f}s waiting for {what}")

    def node_state(self) -> str:
        p = _run(["sinfo", "-h", "-N", "-n", self.nodename, "-o", "%T"], env=self.env(), check=False)
        return p.stdout.strip().lower()

    def _node_idle(self) -> bool:
        state = self.node_state()
        if "drain" in state or "inval" in state:  # e.g. Low RealMemory: does not heal by waiting
            raise SlurmStartError(f"node {self.nodename} is {state}")
        return state.startswith("idle")  # "down"/"unknown" until slurmd has registered

    # ----------------------------------------------------------------- queries
    def scontrol(self, *args: str) -> str:
        return _run(["scontrol", *args], env=self.env()).stdout

    def squeue(self, *args: str) -> str:
        return _run(["squeue", *args], env=self.env()).stdout

    def _diagnose(self) -> str:
        """What the controller thinks of the node (why it is down or drained), if it answers."""
        ctld = self.procs.get("slurmctld")
        if ctld is None or ctld.poll() is not None:
            return ""
        out = []
        for cmd in (["sinfo", "-R"], ["scontrol", "show", "node"]):
            try:
                p = _run(cmd, env=self.env(), timeout=10, check=False)
                out.append(f"$ {' '.join(cmd)}\n{p.stdout}{p.stderr}")
            except (subprocess.SubprocessError, OSError) as e:
                out.append(f"$ {' '.join(cmd)}: {e}")
        return "\n".join(out) + "\n"

    def logs(self, tail: int = 80) -> str:
        """The last lines of every daemon log, for failure reports (a daemon's stderr only where
        it never got as far as its log file)."""
        parts = []
        files = sorted(self.log_dir.glob("*.log")) if self.log_dir.exists() else []
        for err in sorted(self.log_dir.glob("*.stderr")) if self.log_dir.exists() else []:
            log = err.with_suffix(".log")
            log = self.munge_dir / "munged.log" if err.stem == "munged" else log
            if not log.exists() or log.stat().st_size == 0:
                files.append(err)
            elif err.stem == "munged":
                files.append(log)
        for f in files:
            try:
                lines = f.read_text(errors="replace").splitlines()
            except OSError as e:
                lines = [f"<unreadable: {e}>"]
            parts.append(f"===== {f} (last {tail} lines) =====\n" + "\n".join(lines[-tail:]))
        if self.conf.exists():
            parts.append(f"===== {self.conf} =====\n{self.conf.read_text()}")
        return "\n".join(parts) or f"(no logs under {self.root})"

    # ---------------------------------------------------------------- teardown
    def stop(self, timeout: float = 20) -> None:
        """Cancel every job, stop slurmd, slurmctld, munged (in that order), wait for them, and kill
        whatever else this cluster started (job steps, snakemake runs given `env()`). Idempotent."""
        ctld = self.procs.get("slurmctld")
        if ctld is not None and ctld.poll() is None:
            env = self.env()
            user = pwd.getpwuid(os.getuid()).pw_name
            subprocess.run(
                ["scancel", "--quiet", f"--user={user}"], env=env, capture_output=True, timeout=15, check=False
            )
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:  # let slurmd end the job steps itself
                q = subprocess.run(
                    ["squeue", "-h", "-t", "PD,R,CG,S", "-o", "%i"],
                    env=env,
                    capture_output=True,
                    text=True,
                    timeout=15,
                    check=False,
                )
                if q.returncode != 0 or not q.stdout.strip():
                    break
                time.sleep(0.3)
        for name in ("slurmd", "slurmctld", "munged"):
            p = self.procs.get(name)
            if p is None or p.poll() is not None:
                continue
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(5)
        # slurmstepd and the jobs are not our children (slurmd double-forks them)
        for pid in self.cluster_pids():
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass

    def cluster_pids(self) -> list[int]:
        """Live processes that belong to this cluster: their environment names our slurm.conf
        (slurmd passes its environment to slurmstepd; jobs and snakemake runs get it via --export)."""
        marker = f"SLURM_CONF={self.conf}".encode()
        pids = []
        for proc in Path("/proc").iterdir():
            if not proc.name.isdigit() or int(proc.name) == os.getpid():
                continue
            try:
                if marker in (proc / "environ").read_bytes().split(b"\0"):
                    if (proc / "stat").read_text().split(") ", 1)[1].split()[0] != "Z":
                        pids.append(int(proc.name))
            except OSError:
                continue
        return pids

    def running_daemons(self) -> dict[str, int]:
        """Which of the daemons this object started are still alive (name -> pid)."""
        alive = {}
        for name, pid in self.started_pids.items():
            try:
                stat = Path(f"/proc/{pid}/stat").read_text()
            except OSError:
                continue
            if stat.split(") ", 1)[1].split()[0] != "Z":
                alive[name] = pid
        return alive

    def cleanup(self) -> None:
        shutil.rmtree(self.root, ignore_errors=True)


if __name__ == "__main__":  # bring a cluster up by hand: python tests/slurm_cluster.py
    c = SlurmCluster.create()
    try:
        c.start()
        print(
            f"cluster up under {c.root}; in another shell:\n  export SLURM_CONF={c.conf} "
            f"PATH={c.bin_dir}:$PATH HEXPIPE_SLURM_PARTITION={c.partition}\n{c.scontrol('show', 'node')}"
        )
        print("Ctrl-C to stop")
        signal.pause()
    except SlurmStartError as e:
        print(e, file=sys.stderr)
        sys.exit(1)
    except KeyboardInterrupt:
        pass
    finally:
        c.stop()
        print("stopped; still alive:", c.running_daemons() or "none")
        c.cleanup()
