"""The book's dictionaries: RBF centres, and the one constructor of a dictionary."""

from __future__ import annotations

import numpy as np
import scipy.cluster.vq

from quadtank.core.validate import as_finite_array, non_negative_int, positive_int
from quadtank.koopman.observables import FAMILY_NAMES, FAMILY_SETS, PAPER_FAMILIES, PAPER_SIGMA, RBF, Dictionary

__all__ = ["PAPER_M", "kmeans_centres", "paper_dictionary", "family_dictionary", "lifted_rank", "dictionary_from"]

PAPER_M = 8  # number of RBF centres (Table II) [-]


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


def paper_dictionary(h_train, m: int = PAPER_M, sigma: float = PAPER_SIGMA, seed: int = 0) -> Dictionary:
    """The dictionary of Section IV-A with k-means centres from ``h_train``.

    Parameters
    ----------
    h_train, m, sigma, seed
        As for :func:`family_dictionary`; ``m`` is at least 1 here.

    Returns
    -------
    Dictionary
        The 24 elementwise observables and ``m`` RBFs.
    """
    return family_dictionary("paper", h_train, positive_int(m, "m"), sigma, seed)


def family_dictionary(families: str, h_train, m: int = 0, sigma: float = PAPER_SIGMA, seed: int = 0) -> Dictionary:
    """A named set of elementwise families (:data:`FAMILY_SETS`) plus ``m`` k-means RBFs.

    Parameters
    ----------
    families : str
        A key of :data:`FAMILY_SETS`.
    h_train : array_like, shape (n, 4)
        Training levels [cm] (for the RBF centres).
    m : int
        Number of RBF centres; 0 for none.
    sigma : float
        RBF bandwidth [cm^2].
    seed : int
        Seed of the k-means++ start.

    Returns
    -------
    Dictionary
        The lifting.

    Examples
    --------
    >>> h = np.random.default_rng(0).uniform(5, 15, (50, 4))
    >>> family_dictionary("torricelli", h).labels[4:6]
    ['sqrt_abs(h1)', 'sqrt_abs(h2)']
    >>> family_dictionary("torricelli", h).size, family_dictionary("paper", h, m=8).size
    (8, 32)
    """
    if families not in FAMILY_SETS:
        raise ValueError(f"families must be one of {sorted(FAMILY_SETS)}, got {families!r}")
    m = non_negative_int(m, "m")
    extra = (RBF(kmeans_centres(h_train, m, seed), sigma),) if m else ()
    return Dictionary(FAMILY_SETS[families] + extra)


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


def dictionary_from(families, rbf: int, sigma: float, h_train, seed: int = 0) -> Dictionary:
    """A dictionary from plain data: family names of :data:`FAMILY_NAMES` and a number of RBF centres.

    Parameters
    ----------
    families : sequence of str
        Elementwise families, each at most once, in the order given.
    rbf : int
        Gaussian RBF centres (k-means of ``h_train``; 0 for none).
    sigma : float
        Their width [cm^2] (the RBF's sigma).
    h_train : array_like, shape (n, 4)
        Training levels [cm] (the centres are taken from them).
    seed : int
        Seed of the k-means start.

    Returns
    -------
    Dictionary
        The dictionary.

    Examples
    --------
    >>> h = np.random.default_rng(0).uniform(5, 15, (50, 4))
    >>> dictionary_from(["h", "sqrt_abs"], 0, 20.0, h).size
    8
    """
    if isinstance(families, str) or not all(isinstance(f, str) for f in families):
        raise ValueError(f"families must be a list of names of {FAMILY_NAMES}, got {families!r}")
    unknown = [f for f in families if f not in FAMILY_NAMES]
    if unknown:
        raise ValueError(f"families: {unknown[0]!r} is not one of {FAMILY_NAMES}")
    if len(set(families)) != len(families):
        raise ValueError("families: a family is listed twice")
    rbf = non_negative_int(rbf, "rbf")
    if not families and not rbf:
        raise ValueError("families: a dictionary needs at least one family or one RBF centre")
    if rbf and not (np.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma must be a positive width, got {sigma!r}")
    chosen = tuple(PAPER_FAMILIES[FAMILY_NAMES.index(f)] for f in families)
    return Dictionary(chosen + ((RBF(kmeans_centres(h_train, rbf, seed), sigma),) if rbf else ()))
