"""CasADi plumbing: the silenced banner and the JIT scratch folder (quadtank.casadi_tools)."""

import os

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
