"""CasADi plumbing: the silenced banner and the JIT scratch folder (quadtank.casadi_tools)."""

import os

import casadi as ca
import pytest

from quadtank import casadi_tools


def test_silenced_stdout_swallows_python_and_c_output(capfd):
    with casadi_tools.silenced_stdout():
        print("from python")
        os.write(1, b"from C\n")
    print("after")
    out = capfd.readouterr().out
    assert "from python" not in out and "from C" not in out and "after" in out


def test_scratch_directory_is_used_and_removed(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with casadi_tools.scratch_directory(True):
        inside = os.getcwd()
        open("x.c", "w").close()
    assert os.getcwd() == str(tmp_path) and not os.path.exists(inside) and list(tmp_path.iterdir()) == []
    with casadi_tools.scratch_directory(False):
        assert os.getcwd() == str(tmp_path)


def test_jit_options_name_the_build():
    opts = casadi_tools.jit_options("bilinear_koopman")
    assert opts["jit"] and opts["jit_name"] == "quadtank_jit_bilinearkoopman"


def test_a_damaged_compiled_library_is_built_again_never_loaded(tmp_path, capsys):
    try:
        casadi_tools.compiler()
    except ValueError:
        pytest.skip("no C compiler on this machine")
    x = ca.SX.sym("x", 2)
    fun = ca.Function("twice_sum", [x], [2 * ca.sum1(x)])
    first = casadi_tools.compiled(fun, tmp_path)
    assert float(first([1.0, 2.0])) == 6.0
    [library] = tmp_path.glob("twice_sum-*.so")
    assert (tmp_path / (library.name + ".sha256")).exists()
    damaged = tmp_path / "damaged"  # a new file put in its place: this process still maps the old one
    damaged.write_bytes(library.read_bytes()[:200])  # truncated, as by a full disk
    os.replace(damaged, library)
    again = casadi_tools.compiled(fun, tmp_path)
    assert "does not match its recorded hash; it is built again" in capsys.readouterr().err
    assert float(again([1.0, 2.0])) == 6.0 and library.stat().st_size > 200
