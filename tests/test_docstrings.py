"""Every public function, class and method of the package has a numpydoc docstring that documents its parameters.

Checked with numpydoc's own validator (as python-control's
``docstrings_test.py`` does): a summary line, a docstring at all, every
parameter of the signature in a Parameters section, none that is not in the
signature, and a description for each. Public means listed in a module's
``__all__``, and the public methods and properties of those classes.

Two conventions of the package are honoured:

- a frozen settings dataclass documents its fields by a trailing comment
  with the unit, beside the field (do-mpc style), not in a Parameters list;
- a method that overrides a documented method of a package base class with
  the same parameters may keep a one-line docstring: the parameters are
  documented once, on the base (``Model.step``, ``Observable.numpy``, ...).
"""

import dataclasses
import importlib
import inspect
import pkgutil

import numpydoc.validate
import pytest

import quadtank

CODES = {"GL08", "SS01", "PR01", "PR02", "PR07"}


def _public():
    out = []
    for info in pkgutil.walk_packages(quadtank.__path__, prefix="quadtank."):
        leaf = info.name.rsplit(".", 1)[-1]
        if leaf.startswith("_"):
            continue
        module = importlib.import_module(info.name)
        for name in getattr(module, "__all__", ()):
            obj = getattr(module, name)
            if inspect.ismodule(obj) or not (inspect.isfunction(obj) or inspect.isclass(obj)):
                continue
            if getattr(obj, "__module__", None) != module.__name__:
                continue  # re-exported: checked where it is defined
            out.append(f"{module.__name__}.{name}")
            if inspect.isclass(obj):
                for attr, value in vars(obj).items():
                    if attr.startswith("_"):
                        continue
                    if inspect.isfunction(value) or isinstance(value, (property, classmethod, staticmethod)):
                        out.append(f"{module.__name__}.{name}.{attr}")
    return sorted(out)


def _resolve(path):
    parts = path.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for part in parts[i:]:
            obj = inspect.getattr_static(obj, part) if inspect.isclass(obj) else getattr(obj, part)
        return obj
    raise ImportError(path)


def _documented_on_a_base(path) -> bool:
    """The method overrides a package base-class method with the same parameters, and that one is documented."""
    module, cls_name, attr = path.rsplit(".", 2)
    cls = getattr(importlib.import_module(module), cls_name)
    mine = inspect.signature(getattr(cls, attr)).parameters
    for base in cls.__mro__[1:]:
        if attr in vars(base) and base.__module__.startswith("quadtank"):
            theirs = inspect.signature(getattr(base, attr)).parameters
            if list(theirs) == list(mine):
                base_path = f"{base.__module__}.{base.__name__}.{attr}"
                return not {e[0] for e in numpydoc.validate.validate(base_path)["errors"]} & CODES
    return False


PUBLIC = _public()


def test_the_public_api_is_large_enough_to_mean_something():
    assert len(PUBLIC) > 150


@pytest.mark.parametrize("path", PUBLIC)
def test_docstring(path):
    obj = _resolve(path)
    codes = CODES
    if inspect.isclass(obj) and dataclasses.is_dataclass(obj):
        codes = {"GL08", "SS01"}  # fields are documented beside each field, with units
    if inspect.isclass(obj) and getattr(obj, "_is_protocol", False):
        codes = {"GL08", "SS01"}  # a protocol has no constructor of its own
    if isinstance(obj, property):
        codes = {"GL08", "SS01"}
    errors = [(c, m) for c, m in numpydoc.validate.validate(path)["errors"] if c in codes]
    if errors and {c for c, _ in errors} <= {"PR01", "PR07"} and path.count(".") >= 3 and _documented_on_a_base(path):
        errors = []
    assert not errors, f"{path}: " + "; ".join(f"{c} {m}" for c, m in errors)
