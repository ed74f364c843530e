"""The sandbox a submission runs in: bubblewrap, with no network and a read-only system.

A student's code runs only in the Jupyter kernel, and the kernel runs only
inside ``bwrap`` (Debian's ``bubblewrap``), beside the grader's worker that
drives it (nbclient), so that whatever the kernel sends is read inside too:

- every namespace of its own (``--unshare-all``): no network (loopback
  only, and the worker talks to its kernel over Unix sockets in the
  sandbox's own ``/tmp``), its own PID namespace (every process it starts,
  double forks and new sessions included, ends with it), its own IPC and
  hostname;
- the user ``nobody`` (uid and gid 65534), with no capability;
- a root of its own, read-only: the system's ``/usr`` and the Python, the
  virtual environment and the package it needs, bound read-only; nothing
  of the grader's home, the roster, the secret or another submission, and
  nothing of the host writable;
- a ``/tmp`` of its own (a tmpfs of :data:`TMPFS_MB`, gone with the sandbox);
- an empty environment but for the few variables it needs (and ``bwrap``
  itself, the first process inside, starts with none);
- limits set before anything starts (util-linux's ``prlimit``): address
  space, file size, CPU time, no core files;
- it dies with its parent (``--die-with-parent``).

The notebook comes in on stdin and the worker's result goes out on stdout,
to files the grader opened: nothing inside can write another file of the
grader's. :func:`kernel_spec` can also start a kernel alone in a sandbox of
its own, talking to a worker outside through one folder bound writable and
locked once the kernel is up (:func:`lock_folder`).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from quadtank.core.validate import positive_int

__all__ = ["BWRAP", "FILE_MB", "TMPFS_MB", "LOCKED_UID", "NOBODY", "MAX_TASKS", "bwrap", "check_sandbox",
           "command", "kernel_spec", "lock_folder", "task_group", "end_group"]

#: The bubblewrap executable.
BWRAP = "bwrap"

#: Largest file a submission may write [MiB].
FILE_MB = 256

#: Size of a submission's /tmp and home (a tmpfs: memory) [MiB].
TMPFS_MB = 512

#: The host user that owns a kernel's socket folder once the kernel is up: one the sandbox is not [-].
LOCKED_UID = 65534

#: The uid and gid a submission runs as [-].
NOBODY = 65534

#: Most processes and threads of one submission: its worker, its kernel and all they start [-].
MAX_TASKS = 512

#: Where a pids cgroup for one submission may be made: cgroup v1's pids hierarchy, or v2's root.
CGROUP_ROOTS = (Path("/sys/fs/cgroup/pids"), Path("/sys/fs/cgroup"))

#: Variables passed into the sandbox from the grader's environment, when set.
PASSED = ("QUADTANK_THREADS", "QUADTANK_FAST", "OMP_NUM_THREADS", "LANG")


def bwrap() -> str:
    """The path of ``bwrap``, or a ``RuntimeError`` that says how to install it.

    Returns
    -------
    str
        The executable.
    """
    found = shutil.which(BWRAP)
    if found is None:
        raise RuntimeError("grading runs every submission in a bubblewrap sandbox, and bwrap is not installed "
                           "(Debian: apt-get install bubblewrap)")
    return found


def _binds() -> list:
    """The read-only binds: the system's /usr (and its links), this Python, its environment and the package."""
    package = Path(__file__).resolve().parent.parent
    roots = {Path(sys.base_prefix).resolve(), Path(sys.prefix).resolve(), package}
    args = ["--ro-bind", "/usr", "/usr"]
    for link in ("lib", "lib64", "bin", "sbin"):
        target = Path("/") / link
        if target.is_symlink():
            args += ["--symlink", os.readlink(target), str(target)]
        elif target.is_dir():
            args += ["--ro-bind", str(target), str(target)]
    for name in ("/etc/ld.so.cache", "/etc/localtime", "/etc/alternatives"):
        args += ["--ro-bind-try", name, name]
    for root in sorted(roots):
        if root != Path("/usr") and Path("/usr") not in root.parents:
            args += ["--ro-bind", str(root), str(root)]
    return args


def command(sockets, memory_mb: int, cpu_seconds: int) -> list:
    """The argv that runs a command in the sandbox: bwrap, its binds and limits, then this Python.

    Parameters
    ----------
    sockets : str or os.PathLike or None
        The one folder bound writable (a kernel's connection file and
        sockets, when the kernel alone runs inside), at the same path
        inside; None binds nothing writable (the grader's worker and its
        kernel run inside together, and talk through the sandbox's /tmp).
    memory_mb : int
        Address-space limit of every process inside [MiB].
    cpu_seconds : int
        CPU-time limit of every process inside [s].

    Returns
    -------
    list of str
        Ends with this Python: append its arguments.
    """
    memory_mb = positive_int(memory_mb, "memory_mb")
    cpu_seconds = positive_int(cpu_seconds, "cpu_seconds")
    writable = [] if sockets is None else ["--bind", str(Path(sockets).resolve()), str(Path(sockets).resolve())]
    env = ["--setenv", "HOME", "/tmp/home", "--setenv", "PATH", f"{Path(sys.executable).parent}:/usr/bin:/bin",
           "--setenv", "QUADTANK_CACHE", "/tmp/cache", "--setenv", "TQDM_DISABLE", "1",
           "--setenv", "MPLBACKEND", "Agg", "--setenv", "PYTHONDONTWRITEBYTECODE", "1",
           # the package bound below, importable whether it is installed or only on the grader's path
           "--setenv", "PYTHONPATH", str(Path(__file__).resolve().parent.parent.parent)]
    for name in PASSED:
        if name in os.environ:
            env += ["--setenv", name, os.environ[name]]
    # bwrap itself starts with an empty environment: it is the namespace's first process, and its
    # /proc/1/environ is readable from inside
    return ["/usr/bin/env", "-i", bwrap(), "--unshare-all", "--unshare-user", "--uid", str(NOBODY), "--gid", str(NOBODY),
            "--die-with-parent", "--new-session", "--clearenv", *env,
            # the binds come after /tmp's tmpfs: a checkout under /tmp stays visible
            "--size", str(TMPFS_MB * 2**20), "--tmpfs", "/tmp", "--dir", "/tmp/home", *_binds(),
            "--dev", "/dev", "--proc", "/proc", *writable, "--remount-ro", "/", "--chdir", "/tmp",
            *_limited(memory_mb, cpu_seconds)]


def _limited(memory_mb: int, cpu_seconds: int) -> list:
    """This Python under util-linux's ``prlimit``: address space, file size, CPU time, no core files."""
    return ["prlimit", f"--as={memory_mb * 2**20}", f"--fsize={FILE_MB * 2**20}", f"--cpu={cpu_seconds}", "--core=0",
            "--", sys.executable]


def kernel_spec(sockets, memory_mb: int, cpu_seconds: int, isolated: bool = True) -> dict:
    """A Jupyter kernel spec whose kernel starts in the sandbox.

    Parameters
    ----------
    sockets : str or os.PathLike
        The kernel's connection folder (:func:`command`).
    memory_mb : int
        Address-space limit [MiB].
    cpu_seconds : int
        CPU-time limit [s].
    isolated : bool
        In the sandbox (the default); ``False`` starts the kernel as the
        grader's user, under the same limits but with no isolation.

    Returns
    -------
    dict
        The contents of a ``kernel.json``.
    """
    if isolated:
        argv = command(sockets, memory_mb, cpu_seconds)
    else:
        argv = _limited(positive_int(memory_mb, "memory_mb"), positive_int(cpu_seconds, "cpu_seconds"))
    argv = argv + ["-m", "ipykernel_launcher", "-f", "{connection_file}"]
    return {"argv": argv, "display_name": "Python 3 (quadtank sandbox)", "language": "python"}


def check_sandbox(memory_mb: int) -> None:
    """Start the sandbox once and see that it works, before any submission runs.

    Parameters
    ----------
    memory_mb : int
        Address-space limit to try [MiB].

    Raises
    ------
    RuntimeError
        Naming the reason: bwrap missing, or unable to make its namespaces
        (unprivileged user namespaces turned off on this machine, say).
    """

    argv = command(None, memory_mb, 60) + ["-c", "import quadtank.course.worker"]
    try:
        done = subprocess.run(argv, capture_output=True, timeout=120, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        raise RuntimeError("the bubblewrap sandbox did not start within 120 s") from None
    if done.returncode != 0:
        said = (done.stderr or b"").decode(errors="replace").strip().splitlines()[-1:] or ["no message"]
        raise RuntimeError(f"the bubblewrap sandbox cannot start here ({said[0][:200]}); grading needs it, "
                           "and unprivileged user namespaces if the grader is not root")


def task_group(name: str) -> Path | None:
    """A pids cgroup of :data:`MAX_TASKS` tasks for one submission, or None where none can be made here.

    Parameters
    ----------
    name : str
        Unique among the submissions being graded (it names the group's folder).

    Returns
    -------
    pathlib.Path or None
        The group's folder: write a pid to its ``cgroup.procs`` to put that
        process, and all it starts, in it; :func:`end_group` removes it.
    """
    for root in CGROUP_ROOTS:
        procs = root / "cgroup.procs"
        if not procs.is_file() or not os.access(root, os.W_OK):
            continue
        control = root / "cgroup.subtree_control"
        if root.name != "pids" and (not control.is_file() or "pids" not in control.read_text().split()):
            continue
        group = root / f"quadtank-{name}"
        try:
            group.mkdir()
            (group / "pids.max").write_text(str(MAX_TASKS))
            return group
        except OSError:
            end_group(group)
    return None


def end_group(group: Path | None) -> None:
    """Kill whatever is left in a group of :func:`task_group` and remove it.

    Parameters
    ----------
    group : pathlib.Path or None
        The group (None: nothing to do).
    """
    import signal
    import time

    if group is None or not group.is_dir():
        return
    for _ in range(50):
        try:
            pids = [int(p) for p in (group / "cgroup.procs").read_text().split()]
        except (OSError, ValueError):
            pids = []
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
        try:
            group.rmdir()
            return
        except OSError:
            time.sleep(0.1)


def lock_folder(folder) -> None:
    """Take a kernel's socket folder away from the sandbox once the kernel has made its sockets.

    The kernel runs as the grader's own host user without capabilities.
    Where the grader is root, the folder is given to :data:`LOCKED_UID`
    with mode 0555, so nothing inside can write to it or change that. As
    another user, the folder can only be made read-only (mode 0555), which
    its owner inside could undo.

    Parameters
    ----------
    folder : str or os.PathLike
        The folder bound writable into the sandbox.
    """
    if os.geteuid() == 0:
        os.chown(folder, LOCKED_UID, LOCKED_UID)
    os.chmod(folder, 0o555)
