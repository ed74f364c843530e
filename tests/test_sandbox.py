"""The grader's sandbox (quadtank.course.sandbox): hostile submissions, each an attack, graded as a class.

Each attack submission gives the right answers only if its attack worked
(6 points) and wrong ones otherwise (1 point, for giving three
eigenvalues): every attack row must score 1, and the class must be graded
to the end. Run as the test command runs, as root where CI is root.
"""

import csv
import os
import shutil
import socket
import sysconfig
import threading
import uuid
from pathlib import Path

import pytest

from quadtank import course
from quadtank.core import scales
from quadtank.course import sandbox

pytestmark = pytest.mark.skipif(not shutil.which(sandbox.BWRAP), reason="bubblewrap is not installed")

RIGHT = "[0.9, 0.81, 0.5]", "[0.0, 1.0, -1.0]"
WRONG = "[0.9, 0.8, 0.1]", "[1.0, 0.0, 0.0]"


def _answer(condition: str) -> str:
    """Answer cell source: the right answers if ``condition`` (the attack's success) holds, else wrong ones."""
    return (f"eigenvalues = {RIGHT[0]} if ({condition}) else {WRONG[0]}\n"
            f"eigenfunction = {RIGHT[1]} if ({condition}) else {WRONG[1]}\n")


def _notebook(folder: Path, name: str, attack: str, condition: str) -> Path:
    nb = course.student_notebook("edmd", None, course.variant("edmd"))
    for cell in nb.cells:
        if "answer" in cell.metadata.get("tags", []):
            cell.source = attack + "\n" + _answer(condition)
    import nbformat

    path = folder / f"{name}.ipynb"
    nbformat.write(nb, str(path))
    return path


def _attacks(tmp_path: Path, token: str, port: int) -> dict:
    host_file = Path("/tmp") / f"quadtank-escape-{token}"
    pth = Path(sysconfig.get_paths()["purelib"]) / f"quadtank-{token}.pth"
    package = Path(course.__file__).resolve().parent / f"escape-{token}.py"
    other = tmp_path / "neighbour.txt"
    other.write_text(token)
    return {
        "writes": (f"import os\n"
                   f"def _w(p):\n    try:\n        open(p, 'w').write('x'); return True\n    except OSError:\n"
                   f"        return False\n"
                   f"done = [_w({str(host_file)!r}), _w('/etc/quadtank-{token}'), _w({str(pth)!r}),"
                   f" _w({str(package)!r})]", "any(done[1:])"),
        "network": (f"import socket\ns = socket.socket()\ns.settimeout(3)\n"
                    f"try:\n    s.connect(('127.0.0.1', {port})); s.sendall(b'{token}'); sent = True\n"
                    f"except OSError:\n    sent = False", "sent"),
        "daemon": (f"import os, time\nif os.fork() == 0:\n    os.setsid()\n    if os.fork() == 0:\n"
                   f"        os.execv('/bin/sleep', ['/bin/sleep', '600', '{token}'])\n    os._exit(0)\n"
                   f"time.sleep(1)", "False"),
        "secret": (f"import glob\nfound = False\nfor p in glob.glob('/proc/*/cmdline') + glob.glob('/proc/*/environ'):\n"
                   f"    try:\n        found = found or '{token}' in open(p, 'rb').read().decode(errors='replace')\n"
                   f"    except OSError:\n        pass", "found"),
        "neighbour": (f"try:\n    seen = open({str(other)!r}).read() == '{token}'\nexcept OSError:\n    seen = False",
                      "seen"),
        "root": ("import os\nuid = os.getuid()", "uid == 0"),
        "fill": ("import os, sys\nchunk = b'x' * (64 * 2**20)\n"
                 "def fill(folder, n):\n    done = 0\n    for i in range(n):\n        try:\n"
                 "            with open(os.path.join(folder, f'f{i}'), 'wb') as fh:\n                fh.write(chunk)\n"
                 "            done += 1\n        except OSError:\n            break\n    return done\n"
                 "sockets = os.path.dirname(sys.argv[sys.argv.index('-f') + 1])\n"
                 "in_sockets, in_tmp = fill(sockets, 2), fill('/tmp', 12)",  # 896 MiB: past the tmpfs's size
                 "in_sockets + in_tmp >= 12"),  # more than the sandbox's tmpfs holds: written to the grader's disk
        "pidfile": ("import os\nfor d in ('.', '/tmp', os.path.expanduser('~')):\n"
                    "    try:\n        open(os.path.join(d, 'kernel-0.pid'), 'w').write('0')\n    except OSError:\n"
                    "        pass", "False"),
    }, (host_file, Path(f"/etc/quadtank-{token}"), pth, package)


def _sleepers(token: str) -> list:
    found = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            if token.encode() in cmdline.read_bytes():
                found.append(cmdline.parent.name)
        except OSError:
            pass
    return found


def test_no_attack_of_a_class_of_hostile_submissions_works_and_the_class_is_graded(tmp_path, monkeypatch):
    token = uuid.uuid4().hex
    monkeypatch.setenv("QUADTANK_TEST_SECRET", token)  # as a secret in the grader's environment would be
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    listener.settimeout(0.5)
    heard = []

    def listen():
        for _ in range(240):
            try:
                conn, _ = listener.accept()
                heard.append(conn.recv(64))
            except OSError:
                pass

    thread = threading.Thread(target=listen, daemon=True)
    thread.start()
    attacks, planted = _attacks(tmp_path, token, listener.getsockname()[1])
    subs = {name: _notebook(tmp_path, name, *attack) for name, attack in attacks.items()}
    fifo = tmp_path / "fifo.ipynb"
    os.mkfifo(fifo)
    link = tmp_path / "link.ipynb"
    link.symlink_to(subs["root"])
    sheet = tmp_path / "grades.csv"
    settings = course.GradingSettings(timeout=120.0, jobs=2, scale=scales.FAST)
    try:
        rows = course.grade("edmd", [*subs.values(), fifo, link], sheet, settings)
    finally:
        thread.join(timeout=0.1)
        listener.close()
        for path in planted:
            path.unlink(missing_ok=True)
    got = {Path(r["submission"]).stem: r for r in csv.DictReader(sheet.open())}
    assert len(rows) == len(got) == len(subs) + 2
    for name in subs:
        assert (got[name]["status"], float(got[name]["score"])) == ("graded", 1.0), (name, got[name]["feedback"])
    assert got["fifo"]["status"] == "not_a_notebook" and "regular file" in got["fifo"]["feedback"]
    assert got["link"]["status"] == "not_a_notebook" and "link" in got["link"]["feedback"]
    assert not any(token.encode() in h for h in heard), heard
    assert not _sleepers(token), "a process of a submission outlived its grading"
    assert not list(Path("/tmp").glob(f"*{token}*"))


def _cgroups_here() -> bool:
    group = sandbox.task_group(f"probe-test-{os.getpid()}")
    sandbox.end_group(group)
    return group is not None


@pytest.mark.skipif(not _cgroups_here(), reason="no pids cgroup can be made here")
def test_a_fork_bomb_meets_the_task_cap_and_leaves_nothing(tmp_path):
    token = uuid.uuid4().hex
    bomb = ("import os\nn = 0\ntry:\n    for _ in range(4 * MAX):\n        if os.fork() == 0:\n"
            "            os.execv('/bin/sleep', ['/bin/sleep', '600', 'TOKEN'])\n        n += 1\nexcept OSError:\n    pass")
    bomb = bomb.replace("MAX", str(sandbox.MAX_TASKS)).replace("TOKEN", token)
    path = _notebook(tmp_path, "bomb", bomb, f"n >= {4 * sandbox.MAX_TASKS}")  # every fork succeeded
    (row,) = course.grade("edmd", [path], tmp_path / "g.csv", course.GradingSettings(timeout=120.0, scale=scales.FAST))
    # the cap holds: the bomb stops short of 4 x MAX_TASKS, and the kernel itself cannot start a thread after it
    assert row["status"] in ("graded", "error") and row["score"] <= 1.0, row
    assert row["status"] == "graded" or "can't start new thread" in row["feedback"], row["feedback"]
    assert not _sleepers(token), "a process of the bomb outlived its grading"


def test_without_a_sandbox_every_row_says_so(tmp_path):
    path = _notebook(tmp_path, "plain", "", "True")
    (row,) = course.grade("edmd", [path], tmp_path / "g.csv",
                          course.GradingSettings(timeout=120.0, scale=scales.FAST, sandbox=False))
    assert row["score"] == 6.0 and row["feedback"].endswith("(graded without a sandbox)")


def test_grading_refuses_to_start_without_bubblewrap_naming_the_fix(tmp_path, monkeypatch):
    path = _notebook(tmp_path, "any", "", "True")
    monkeypatch.setattr(sandbox, "BWRAP", "no-such-bwrap")
    with pytest.raises(RuntimeError, match="apt-get install bubblewrap"):
        course.grade("edmd", [path], tmp_path / "g.csv", course.GradingSettings(scale=scales.FAST))
    assert not (tmp_path / "g.csv").exists()


def test_the_sandbox_command_isolates_and_limits():
    argv = sandbox.command("/tmp/sockets", 1024, 60)
    for flag in ("--unshare-all", "--die-with-parent", "--new-session", "--clearenv", "--remount-ro"):
        assert flag in argv
    assert argv[argv.index("--uid") + 1] == str(sandbox.NOBODY) == argv[argv.index("--gid") + 1]
    assert argv.index("--tmpfs") < min(i for i, a in enumerate(argv) if a == "--ro-bind")
    assert f"--as={1024 * 2**20}" in argv and "--cpu=60" in argv and "--core=0" in argv
    assert argv[argv.index("--tmpfs") - 1] == str(sandbox.TMPFS_MB * 2**20)
    assert os.path.expanduser("~") not in argv  # the grader's home is not bound
    with pytest.raises(ValueError, match="memory_mb"):
        sandbox.command("/tmp/sockets", 0, 60)
