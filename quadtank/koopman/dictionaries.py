"""The book's dictionaries: RBF centres, and the one constructor of a dictionary."""

from __future__ import annotations

import numpy as np
import scipy.cluster.vq

from quadtank.core.validate import as_finite_array, non_negative_int, positive, positive_int
from quadtank.koopman.observables import FAMILY_NAMES, FAMILY_SETS, PAPER_FAMILIES, PAPER_SIGMA, RBF, Dictionary

__all__ = ["PAPER_M", "kmeans_centres", "dictionary", "lifted_rank"]

PAPER_M = 8  #: number of RBF centres (Table II) [-]


def kmeans_centres(h, m: int = PAPER_M, seed: int = 0) -> np.ndarray:
    """``m`` RBF centres by k-means (k-means++ start) on the training levels.

    Deterministic for a given ``seed``; the centres are sorted by their first
    coordinate so their order does not depend on the clustering's labels.

    Parameters
    ----------
    h : array_like, shape (n, n_x)
        Training states.
    m : int
        Number of centres.
    seed : int
        Seed of the k-means++ start.

    Returns
    -------
    numpy.ndarray, shape (m, n_x)
        The centres.
    """
    h = as_finite_array(h, "h")
    m = positive_int(m, "m")
    if h.ndim != 2 or h.shape[0] < m:
        raise ValueError(f"h must have shape (n, n_x) with n >= m={m}, got {h.shape}")
    centres, _ = scipy.cluster.vq.kmeans2(h, int(m), minit="++", seed=np.random.default_rng(seed))
    return centres[np.lexsort(centres.T[::-1])]


def dictionary(h_train, families="paper", rbf: int = 0, sigma: float = PAPER_SIGMA, seed: int = 0) -> Dictionary:
    """The one constructor of a dictionary: elementwise families plus ``rbf`` k-means RBFs on ``h_train``.

    Parameters
    ----------
    h_train : array_like, shape (n, 4)
        Training levels [cm] (the RBF centres are taken from them).
    families : str or sequence of str
        A named set of :data:`FAMILY_SETS` (``"paper"``: Section IV-A's 24
        observables; ``"torricelli"``: :math:`h` and :math:`\\sqrt{|h|}`), or
        family names of :data:`FAMILY_NAMES`, each at most once, in the order given.
    rbf : int
        Gaussian RBF centres (0 for none; Table II has :data:`PAPER_M`).
    sigma : float
        Their width [cm^2] (the RBF's sigma).
    seed : int
        Seed of the k-means++ start.

    Returns
    -------
    Dictionary
        The lifting.

    Examples
    --------
    >>> h = np.random.default_rng(0).uniform(5, 15, (50, 4))
    >>> dictionary(h, "torricelli").labels[4:6]
    ['sqrt_abs(h1)', 'sqrt_abs(h2)']
    >>> dictionary(h, "torricelli").size, dictionary(h, "paper", rbf=PAPER_M).size
    (8, 32)
    >>> dictionary(h, ["h", "sqrt_abs"]).size
    8
    """
    if isinstance(families, str):
        if families not in FAMILY_SETS:
            raise ValueError(f"families must be one of {sorted(FAMILY_SETS)} or a list of {FAMILY_NAMES}, "
                             f"got {families!r}")
        chosen = FAMILY_SETS[families]
    else:
        chosen = _named_families(families)
    rbf = non_negative_int(rbf, "rbf")
    if not chosen and not rbf:
        raise ValueError("families: a dictionary needs at least one family or one RBF centre")
    if not rbf:
        return Dictionary(tuple(chosen))
    return Dictionary(tuple(chosen) + (RBF(kmeans_centres(h_train, rbf, seed), positive(sigma, "sigma")),))


def _named_families(families) -> tuple:
    """The families of a list of names of :data:`FAMILY_NAMES`, each named at most once."""
    try:
        names = list(families)
    except TypeError:
        names = None
    if names is None or not all(isinstance(f, str) for f in names):
        raise ValueError(f"families must be a list of names of {FAMILY_NAMES}, got {families!r}")
    unknown = [f for f in names if f not in FAMILY_NAMES]
    if unknown:
        raise ValueError(f"families: {unknown[0]!r} is not one of {FAMILY_NAMES}")
    if len(set(names)) != len(names):
        raise ValueError("families: a family is listed twice")
    return tuple(PAPER_FAMILIES[FAMILY_NAMES.index(f)] for f in names)


def lifted_rank(dictionary: Dictionary, h) -> int:
    """Numerical rank of the lifted data, each observable scaled to unit RMS.

    Parameters
    ----------
    dictionary : Dictionary
        The lifting.
    h : array_like, shape (n, 4)
        Levels [cm].

    Returns
    -------
    int
        The rank (singular values above ``1e-9 n`` of the largest count).
    """
    Z = dictionary.numpy(h)
    return int(np.linalg.matrix_rank(Z / np.sqrt((Z ** 2).mean(0)), tol=1e-9 * len(Z)))
