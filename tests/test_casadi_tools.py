"""CasADi plumbing: the silenced banner and the JIT scratch folder (quadtank.core.casadi_tools)."""

import os

import casadi as ca
import numpy as np
import pytest

from quadtank.core import casadi_tools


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
    assert "is damaged (its hash or its length); it is built again" in capsys.readouterr().err
    assert float(again([1.0, 2.0])) == 6.0 and library.stat().st_size > 200


def test_the_dense_product_is_compiled_with_its_loops_turned_round_and_gives_the_same_bits(tmp_path):
    """faster_products rewrites the loop this CasADi generates; the compiled products equal CasADi's own, bit for bit."""
    try:
        casadi_tools.compiler()
    except ValueError:
        pytest.skip("no C compiler on this machine")
    rng = np.random.default_rng(3)
    # 6 and 9 columns: blocks of four columns and a remainder; three columns on the right, as a value and two tangents
    w1, w2 = rng.normal(size=(9, 6)), rng.normal(size=(5, 9))
    x = ca.MX.sym("x", 6, 3)
    fun = ca.Function("products", [x], [ca.mtimes(w2, ca.tanh(ca.mtimes(w1, x)))])
    gen = ca.CodeGenerator("products.c", {"with_header": False})
    gen.add(fun)
    gen.generate(str(tmp_path) + os.sep)
    source = (tmp_path / "products.c").read_text()
    assert casadi_tools.DENSE_PRODUCT in source  # a CasADi that writes it otherwise would compile it as it is
    fast = casadi_tools.faster_products(source)
    assert casadi_tools.DENSE_PRODUCT not in fast and casadi_tools.FAST_DENSE_PRODUCT in fast
    assert casadi_tools.faster_products("int main(void) { return 0; }") == "int main(void) { return 0; }"
    built = casadi_tools.compiled(fun, tmp_path / "lib")
    for _ in range(50):
        arg = rng.normal(size=(6, 3)) * 10.0 ** rng.uniform(-3, 3)
        np.testing.assert_array_equal(np.array(built(arg)), np.array(fun(arg)))


def test_the_compile_flags_keep_ieee_arithmetic():
    """No flag of compiled() lets the compiler reorder, fuse or approximate a floating-point operation."""
    try:
        cc = casadi_tools.compiler()
    except ValueError:
        pytest.skip("no C compiler on this machine")
    flags = casadi_tools.compile_flags(cc)
    assert flags[-len(casadi_tools.COMPILE_FLAGS):] == casadi_tools.COMPILE_FLAGS
    assert "-ffp-contract=off" in flags
    for flag in flags:
        assert not flag.startswith(("-ffast-math", "-Ofast", "-march", "-mfma", "-funsafe", "-fassociative")), flag


def test_a_compiled_function_gives_the_virtual_machines_bits_with_and_without_vector_instructions(tmp_path,
                                                                                                   monkeypatch):
    """Products, exp, sqrt, divisions and branches: the same bits compiled with AVX2, without it, and in the VM."""
    try:
        cc = casadi_tools.compiler()
    except ValueError:
        pytest.skip("no C compiler on this machine")
    rng = np.random.default_rng(5)
    w1, w2 = rng.normal(size=(48, 6)), rng.normal(size=(4, 48))
    x = ca.MX.sym("x", 6)
    a = ca.mtimes(w1, x) + 0.1
    a = a / (1 + ca.exp(-a))  # a SiLU layer, as the PINN's
    y = ca.mtimes(w2, a)
    z = ca.if_else(y[0] > 0, ca.sqrt(ca.fabs(y)) / (1 + y ** 2), ca.fmin(y, 0.5) * x[:4])
    fun = ca.Function("mixed", [x], [ca.vertcat(z, ca.jacobian(z, x)[:, :2].reshape((8, 1)))])
    with_avx2 = casadi_tools.compile_flags(cc) != casadi_tools.COMPILE_FLAGS
    built = [casadi_tools.compiled(fun, tmp_path / "native")]
    monkeypatch.setattr(casadi_tools, "_has_avx2", lambda: False)
    casadi_tools.compile_flags.cache_clear()
    try:
        assert casadi_tools.compile_flags(cc) == casadi_tools.COMPILE_FLAGS
        built.append(casadi_tools.compiled(fun, tmp_path / "plain"))
    finally:
        casadi_tools.compile_flags.cache_clear()
    libraries = sorted(p.name for p in tmp_path.rglob("*.so"))
    assert len(libraries) == 2 and (libraries[0] != libraries[1]) == with_avx2  # the flags are in the key
    for _ in range(200):
        arg = rng.normal(size=6) * 10.0 ** rng.uniform(-2, 2)
        expected = np.array(fun(arg))
        for compiled_fun in built:
            np.testing.assert_array_equal(np.array(compiled_fun(arg)), expected)


@pytest.fixture
def c_compiler():
    """The system C compiler, or the test is skipped."""
    try:
        return casadi_tools.compiler()
    except ValueError:
        pytest.skip("no C compiler on this machine")


def test_a_cut_short_library_whose_hash_was_recomputed_is_built_again(tmp_path, capsys, c_compiler):
    """The stamp beside a library matches it, but the library is cut short: its own header says so."""
    import hashlib

    x = ca.SX.sym("x", 2)
    fun = ca.Function("thrice_sum", [x], [3 * ca.sum1(x)])
    casadi_tools.compiled(fun, tmp_path)
    [library] = tmp_path.glob("thrice_sum-*.so")
    assert casadi_tools.whole_elf(library)
    cut = library.read_bytes()[: library.stat().st_size // 2]
    damaged = tmp_path / "damaged"
    damaged.write_bytes(cut)
    os.replace(damaged, library)
    (tmp_path / (library.name + ".sha256")).write_text(hashlib.sha256(cut).hexdigest())  # a stamp that matches
    assert not casadi_tools.whole_elf(library)
    casadi_tools._LOADED.clear()  # a new process: nothing of this library is mapped yet
    again = casadi_tools.compiled(fun, tmp_path)
    assert "built again" in capsys.readouterr().err and float(again([1.0, 2.0])) == 9.0
    assert casadi_tools.whole_elf(library)
    text = tmp_path / "text.so"
    text.write_text("not a library")
    assert not casadi_tools.whole_elf(text) and not casadi_tools.whole_elf(tmp_path / "none.so")


def test_the_compiler_keeps_its_temporaries_in_a_folder_that_is_removed(tmp_path, monkeypatch, c_compiler):
    """A compiler killed mid-build leaves its cc*.s files in its TMPDIR: that is the build's own folder."""
    import subprocess

    seen = []
    real = subprocess.run

    def spy(cmd, **kwargs):
        if "-o" in cmd:  # a build (not the version query)
            seen.append((kwargs.get("env") or {}).get("TMPDIR"))
            assert seen[-1] and os.path.isdir(seen[-1]) and str(cmd[cmd.index("-o") - 1]).startswith(seen[-1])
        return real(cmd, **kwargs)

    monkeypatch.setattr(casadi_tools.subprocess, "run", spy)
    x = ca.SX.sym("x", 2)
    casadi_tools.compiled(ca.Function("four_sum", [x], [4 * ca.sum1(x)]), tmp_path / "lib")
    assert seen and all(not os.path.exists(d) for d in seen)  # every one removed after the build
