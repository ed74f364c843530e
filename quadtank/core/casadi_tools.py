"""CasADi plumbing kept out of the optimal-control code: qpOASES's banner and JIT builds.

- :func:`silenced_stdout` swallows the licence banner qpOASES prints when a
  solver is made and first run;
- :func:`scratch_directory` works in a temporary folder while CasADi JIT
  writes its C sources (it writes them to the working directory);
- :func:`jit_options` are CasADi's options for a JIT build through the
  system compiler;
- :func:`compiled` turns a :class:`casadi.Function` into C, compiles it
  once with the system compiler and loads the shared library; the library
  is cached under the content hash of its C source and the compiler, so a
  later process loads it in milliseconds. The generated C and the library
  live in the cache folder only, never in the source tree. Before it is
  compiled, :func:`faster_products` rewrites the loop of CasADi's dense
  matrix product so that the processor can overlap its steps: every
  element's terms are still added in the same order, so the compiled
  function computes the same bits, and the NMPCs of a lifted model or a
  network run two to three times faster (``benchmarks/nmpc_speed.py``).
  :func:`compile_flags` are the flags: ``-O3``, with AVX2 where the
  processor has it, and IEEE arithmetic kept (no fused multiply-add, no
  reordering), so the vectorised code computes the same bits too.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import hashlib
import io
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca

from quadtank.core.files import atomic_write

__all__ = ["silenced_stdout", "scratch_directory", "jit_options", "compiled", "compiled_or_vm", "whole_elf",
           "compiler", "can_compile",
           "faster_products", "COMPILE_FLAGS", "VECTOR_FLAGS", "compile_flags", "DENSE_PRODUCT", "FAST_DENSE_PRODUCT"]

#: Flags of :func:`compiled`: optimised and vectorised (``-O3``), with IEEE arithmetic kept: no -ffast-math,
#: no -march, and no multiply and add contracted into one rounding (``-ffp-contract=off``). Vectorising
#: only runs independent elements side by side, each with its own operations in their own order, so the
#: compiled function computes what CasADi's virtual machine computes, to rounding, and the same bits with
#: or without :data:`VECTOR_FLAGS`. No -funroll-loops: on the PINN's and the oracle's NMPC it tripled the
#: compile time and made the code no faster.
COMPILE_FLAGS = ("-O3", "-ffp-contract=off", "-fPIC", "-shared")
#: Added to :data:`COMPILE_FLAGS` on an x86-64 processor with AVX2 (:func:`compile_flags`): four doubles
#: per vector instead of two. AVX2 does not bring FMA with it (that is ``-mfma``), so no product is fused.
VECTOR_FLAGS = ("-mavx2",)

#: The product ``z += x @ y`` of dense matrices in CasADi's generated C (``casadi_mtimes_dense``, ``x`` not
#: transposed), as CasADi 3.8 writes it: the inner loop sums along one row of ``x``, and each of its
#: steps waits for the one before (a load, a multiply and an add on the same element of ``z``).
DENSE_PRODUCT = """    for (i=0; i<ncol_y; ++i) {
      for (j=0; j<nrow_x; ++j) {
        for (k=0; k<ncol_x; ++k) {
          z[j + i*nrow_x] += x[j + k*nrow_x] * y[k + i*ncol_x];
        }
      }
    }"""
#: The same sums with the loops turned round: the inner loop runs down four columns of ``x`` at once, and its
#: steps are independent. Each element of ``z`` still gets ``x[j, k] * y[k]`` added for k = 0, 1, ... in turn,
#: each product rounded and then added, so the result is the same to the last bit.
FAST_DENSE_PRODUCT = """    for (i=0; i<ncol_y; ++i) {
      casadi_real* zi = z + i*nrow_x;
      const casadi_real* yi = y + i*ncol_x;
      for (k=0; k+3<ncol_x; k+=4) {
        const casadi_real *x0 = x + k*nrow_x, *x1 = x0 + nrow_x, *x2 = x1 + nrow_x, *x3 = x2 + nrow_x;
        casadi_real y0 = yi[k], y1 = yi[k+1], y2 = yi[k+2], y3 = yi[k+3];
        for (j=0; j<nrow_x; ++j) zi[j] = (((zi[j] + x0[j]*y0) + x1[j]*y1) + x2[j]*y2) + x3[j]*y3;
      }
      for (; k<ncol_x; ++k) {
        const casadi_real* xk = x + k*nrow_x;
        casadi_real yk = yi[k];
        for (j=0; j<nrow_x; ++j) zi[j] += xk[j]*yk;
      }
    }"""


def faster_products(source: str) -> str:
    """CasADi-generated C with its dense matrix product (:data:`DENSE_PRODUCT`) replaced by :data:`FAST_DENSE_PRODUCT`.

    The two loops add the same terms to every element in the same order,
    so the function computes the same bits; the new one lets the
    processor overlap the steps that the old one made wait for each other.
    Code without that loop (or from a CasADi that writes it otherwise) is
    returned as it is: a test checks that this CasADi's code has it.

    Parameters
    ----------
    source : str
        C source from :class:`casadi.CodeGenerator`.

    Returns
    -------
    str
        The source to compile.
    """
    return source.replace(DENSE_PRODUCT, FAST_DENSE_PRODUCT)


@contextlib.contextmanager
def silenced_stdout():
    """Swallow what C code prints to standard output inside the block.

    CasADi routes qpOASES's banner through Python's ``sys.stdout`` (so it
    would land in a notebook cell), or through file descriptor 1 when that
    redirection is off; both are silenced.

    Yields
    ------
    None
        Nothing; the block runs with standard output discarded.
    """
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            sys.__stdout__.flush()
            saved = os.dup(1)
        except (OSError, ValueError, AttributeError):  # no usable descriptor 1
            yield
            return
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        try:
            yield
        finally:
            ctypes.CDLL(None).fflush(None)  # C stdio buffers go to /dev/null, not into later output
            os.dup2(saved, 1)
            os.close(saved)
            os.close(devnull)


@contextlib.contextmanager
def scratch_directory(active: bool):
    """Work in a temporary folder inside the block when ``active``; the folder is removed after.

    Parameters
    ----------
    active : bool
        Without it the block runs where it is.

    Yields
    ------
    None
        Nothing; the block runs in the scratch folder.
    """
    if not active:
        yield
        return
    with tempfile.TemporaryDirectory() as tmp, contextlib.chdir(tmp):
        yield


def jit_options(name: str) -> dict:
    """CasADi options for a JIT build through the system compiler (``-O2``).

    Parameters
    ----------
    name : str
        Stem of the generated file names (non-alphanumerics dropped).

    Returns
    -------
    dict
        Options for :class:`casadi.Function`.
    """
    return {"jit": True, "compiler": "shell", "jit_name": f"quadtank_jit_{''.join(ch for ch in name if ch.isalnum())}",
            "jit_temp_suffix": True, "jit_cleanup": False,
            "jit_options": {"flags": ["-O2"], "verbose": False, "cleanup": False}}


def compiler() -> str:
    """The system C compiler :func:`compiled` uses.

    Returns
    -------
    str
        Path of ``$CC``, ``gcc`` or ``cc``.

    Raises
    ------
    ValueError
        When none is on ``PATH`` (naming ``jit``, the setting that asks for it).
    """
    for name in (os.environ.get("CC"), "gcc", "cc"):
        if name and shutil.which(name):
            return shutil.which(name)
    raise ValueError("jit: compiling needs a C compiler (gcc or cc on PATH, or $CC); none was found")


_SAID_NO_COMPILER = []


def can_compile(say: bool = True) -> bool:
    """Whether :func:`compiled` can work here: a C compiler is on ``PATH``.

    Parameters
    ----------
    say : bool
        Without a compiler, say once per process, in one line on stderr,
        that CasADi's virtual machine runs the loop instead.

    Returns
    -------
    bool
        True when :func:`compiler` finds one.
    """
    try:
        compiler()
    except ValueError:
        if say and not _SAID_NO_COMPILER:
            _SAID_NO_COMPILER.append(True)
            print("jit: no C compiler (gcc, cc or $CC) was found: the closed loops run on CasADi's virtual "
                  "machine, slower but the same", file=sys.stderr)
        return False
    return True


def _has_avx2() -> bool:
    """Whether this is an x86-64 processor that reports AVX2 (Linux's ``/proc/cpuinfo``; elsewhere: no)."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return False
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as fh:
            return any(line.startswith("flags") and "avx2" in line.split() for line in fh)
    except OSError:
        return False


@functools.lru_cache(maxsize=4)
def compile_flags(cc: str | None = None) -> tuple:
    """The flags :func:`compiled` gives the compiler ``cc`` (:func:`compiler` by default).

    :data:`COMPILE_FLAGS`, with :data:`VECTOR_FLAGS` in front where the
    processor has AVX2 and ``cc`` accepts them (a one-line program is
    compiled once per process to find out). The library's cache key holds
    the flags, so a machine without AVX2 never loads a library built for one.

    Parameters
    ----------
    cc : str, optional
        Path of the compiler.

    Returns
    -------
    tuple of str
        The flags.
    """
    cc = compiler() if cc is None else cc
    if not _has_avx2():
        return COMPILE_FLAGS
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp, "probe.c")
        src.write_text("int quadtank_probe(int x) { return x + 1; }\n")
        run = subprocess.run([cc, *VECTOR_FLAGS, *COMPILE_FLAGS, str(src), "-o", str(Path(tmp, "probe.so"))],
                             capture_output=True, text=True, check=False, env=_compiler_env(tmp))
    return VECTOR_FLAGS + COMPILE_FLAGS if run.returncode == 0 else COMPILE_FLAGS


@functools.lru_cache(maxsize=4)
def _compiler_version(path: str) -> str:
    out = subprocess.run([path, "--version"], capture_output=True, text=True, check=False)
    return out.stdout.splitlines()[0] if out.stdout else path


def compiled(fun: ca.Function, folder) -> ca.Function:
    """``fun`` compiled to a shared library once, and loaded from ``folder`` after that.

    Parameters
    ----------
    fun : casadi.Function
        Any CasADi function (SX or MX graph) that code generation supports.
    folder : str or os.PathLike
        Where the libraries live (the package's cache folder).

    Returns
    -------
    casadi.Function
        The compiled function, same name, inputs and outputs; keep it alive
        as long as it is used.

    Raises
    ------
    ValueError
        Without a C compiler, or when compiling fails (the compiler's first
        line of error is given).
    """
    cc = compiler()
    name = fun.name()
    memo = _memo_key(fun, folder, cc)
    if memo in _LOADED:  # built or loaded before by this process: its library is checked again, not regenerated
        target, stamp, loaded = _LOADED[memo]
        if target.exists() and stamp.exists() and \
                stamp.read_text().strip() == hashlib.sha256(target.read_bytes()).hexdigest():
            return loaded
        del _LOADED[memo]
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        gen.add(fun)
        gen.generate(tmp + os.sep)
        source = faster_products(Path(tmp, f"{name}.c").read_text())
    flags = compile_flags(cc)
    key = hashlib.sha256("\0".join([source, _compiler_version(cc), *flags]).encode()).hexdigest()[:20]
    target = Path(folder) / f"{name}-{key}.so"
    stamp = target.with_name(target.name + ".sha256")  # the library's own hash, written after it
    build = not target.is_file()
    if not build:
        recorded = stamp.read_text().strip() if stamp.is_file() else ""
        build = recorded != hashlib.sha256(target.read_bytes()).hexdigest() or not whole_elf(target)
        if build and recorded:  # a damaged library would crash the process that loads it: built again, never loaded
            print(f"jit: the compiled library {target} is damaged (its hash or its length); it is built again",
                  file=sys.stderr)
    if build:  # written over the old one atomically: a process that loads it meanwhile sees one whole copy
        target.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            src = Path(tmp, f"{name}.c")
            src.write_text(source)
            out = Path(tmp, f"{name}.so")
            run = subprocess.run([cc, *flags, str(src), "-o", str(out), "-lm"], capture_output=True, text=True,
                                 check=False, env=_compiler_env(tmp))
            if run.returncode != 0:
                first = (run.stderr.strip().splitlines() or ["no output"])[0][:200]
                raise ValueError(f"jit: compiling {name} failed: {first}")
            library = out.read_bytes()
            try:
                with atomic_write(target, follow=False) as fh:  # another process may compile it: either is whole
                    fh.write(library)
                with atomic_write(stamp, "w", follow=False) as fh:
                    fh.write(hashlib.sha256(library).hexdigest())
            except OSError as exc:  # a full disk, a read-only cache
                raise ValueError(f"jit: cannot store the compiled {name} in {folder} ({exc.strerror})") from None
    if not whole_elf(target):  # what a matching stamp cannot see: a library cut short after its hash was taken
        raise ValueError(f"jit: the compiled library {target} is not a whole shared library; `quadtank cache clear "
                         "--kind compiled` removes it")
    loaded = ca.external(name, str(target))
    if memo is not None:
        if len(_LOADED) >= MAX_LOADED:
            del _LOADED[next(iter(_LOADED))]
        _LOADED[memo] = (target, stamp, loaded)
    return loaded


def _compiler_env(tmp: str) -> dict:
    """The compiler's environment: its own temporaries (``cc*.s``) go to ``tmp``, removed with it on every exit."""
    return {**os.environ, "TMPDIR": tmp, "TMP": tmp, "TEMP": tmp}


def whole_elf(path) -> bool:
    """Whether ``path`` is an ELF file as long as its own header says (a cut-short library is not).

    Parameters
    ----------
    path : str or os.PathLike
        The file.

    Returns
    -------
    bool
        True for a regular file with the ELF magic whose section header
        table, as the header places it, lies inside the file.
    """
    import struct

    try:
        with open(path, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            head = fh.read(64)
    except OSError:
        return False
    if len(head) < 52 or head[:4] != b"\x7fELF" or head[4] not in (1, 2) or head[5] not in (1, 2):
        return False
    order = "<" if head[5] == 1 else ">"
    if head[4] == 2:  # 64-bit
        if len(head) < 64:
            return False
        (shoff,), (shentsize, shnum) = struct.unpack_from(order + "Q", head, 0x28), struct.unpack_from(order + "HH",
                                                                                                       head, 0x3A)
    else:
        (shoff,), (shentsize, shnum) = struct.unpack_from(order + "I", head, 0x20), struct.unpack_from(order + "HH",
                                                                                                       head, 0x2E)
    return os.path.isfile(path) and 0 < shoff and shoff + shentsize * shnum <= size


def compiled_or_vm(fun: ca.Function, folder, required: bool = False) -> ca.Function:
    """:func:`compiled`, or, when compiling is not asked for outright and fails, ``fun`` on the virtual machine.

    The fallback is said once per process, in one line on stderr (the same
    arithmetic, slower).

    Parameters
    ----------
    fun : casadi.Function
        The function.
    folder : str or os.PathLike
        Where the libraries live.
    required : bool
        Compiling was asked for (``jit=True``): a failure is an error.

    Returns
    -------
    casadi.Function
        The compiled function, or ``fun``.
    """
    try:
        return compiled(fun, folder)
    except ValueError as exc:
        if required:
            raise
        if not _SAID_FALLBACK:
            _SAID_FALLBACK.append(True)
            print(f"{str(exc).splitlines()[0]}; CasADi's virtual machine runs it instead (the same arithmetic)",
                  file=sys.stderr)
        return fun


_SAID_FALLBACK = []

#: Libraries :func:`compiled` keeps loaded in a process, at most (the oldest is let go first).
MAX_LOADED = 256
#: What :func:`compiled` has loaded in this process: ``{key: (library, its hash file, function)}``.
_LOADED: dict = {}


def _memo_key(fun: ca.Function, folder, cc: str):
    """A key of everything the library of ``fun`` depends on, from its serialised graph (None if it has none).

    Serialising a graph takes a fraction of the time of generating its C code, so a process that builds
    the same function again (a batch builds each run's NMPC anew) finds its library without regenerating it.
    """
    try:
        graph = fun.serialize()
    except RuntimeError:  # a function CasADi cannot serialise (a Python callback inside): no shortcut
        return None
    digest = hashlib.sha256(graph.encode()).hexdigest()
    return (digest, fun.name(), os.path.abspath(os.fspath(folder)), _compiler_version(cc), compile_flags(cc),
            FAST_DENSE_PRODUCT)
