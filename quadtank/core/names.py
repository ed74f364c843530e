"""The book's model and controller names, with the labels and line styles every table and figure uses.

The bottom of the registry: :mod:`quadtank.controllers` adds to each name the
builder that turns models into a controller, and every module that only needs
a name or a label (identification, the report, the plots) reads it here.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Name", "NAMES", "MODEL_NAMES", "CONTROLLER_NAMES", "label", "short_label", "style"]


@dataclass(frozen=True)
class Name:
    """One model or controller name of the book."""

    name: str  # key used by the command line, batches, results and files
    label: str  # legend label of the figures
    short: str  # row label of the tables
    color: str  # matplotlib colour
    linestyle: str  # matplotlib line style
    needs_model: bool  # True for an NMPC on an identified (or the true) model


#: Every model and controller name, in the order the book lists them.
NAMES = {n.name: n for n in (
    Name("bilinear_koopman", "Bilinear Koopman", "Bilinear Koopman", "C0", "-", True),
    Name("linear_koopman", "Linear Koopman", "Linear Koopman", "C2", "--", True),
    Name("linearization", "State-space linearisation", "Linearisation", "C3", ":", True),
    Name("pinn", "PINN", "PINN", "C1", "-.", True),
    Name("oracle", "Oracle (true plant)", "Oracle (true plant)", "C7", "-", True),
    Name("dpid", "Decentralised PI (DPID)", "DPID", "C4", "-", False),
)}
#: The identified models (and the oracle): every name an NMPC runs on.
MODEL_NAMES = tuple(name for name, n in NAMES.items() if n.needs_model)
#: Every controller name.
CONTROLLER_NAMES = tuple(NAMES)


def label(name: str) -> str:
    """Legend label of a name (the name itself when it is not registered).

    Parameters
    ----------
    name : str
        A model or controller name.

    Returns
    -------
    str
        The label.

    Examples
    --------
    >>> label("dpid"), label("mine")
    ('Decentralised PI (DPID)', 'mine')
    """
    return NAMES[name].label if name in NAMES else name


def short_label(name: str) -> str:
    """Table row label of a name (the name itself when it is not registered).

    Parameters
    ----------
    name : str
        A model or controller name.

    Returns
    -------
    str
        The label.
    """
    return NAMES[name].short if name in NAMES else name


def style(name: str) -> tuple:
    """``(label, color, linestyle)`` of a name for matplotlib; unregistered names get the default colour.

    Parameters
    ----------
    name : str
        A model or controller name.

    Returns
    -------
    tuple
        ``(label, color or None, linestyle)``.
    """
    n = NAMES.get(name)
    return (n.label, n.color, n.linestyle) if n else (name, None, "-")
