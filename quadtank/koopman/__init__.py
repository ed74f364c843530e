r"""Koopman surrogates: a lifting dictionary, bilinear and linear realisations.

The dictionary of Section IV-A lifts the four levels into

.. math::

    z = \psi(h) &= [h,\ \sqrt{|h|},\ \sin h,\ \cos h,\ h^2,\ |h|,\ \phi_1(h), \dots, \phi_M(h)],\\
    \phi_j(h) &= e^{-\|h - c_j\|^2/\sigma},

32 observables with :math:`M = 8` (Table II). On top of it:

- :class:`BilinearKoopman` (Section II-C):
  :math:`z_{k+1} = A z_k + \sum_j (B_j z_k)\, u_{j,k} + D u_k`;
- :class:`LinearKoopman` (EDMDc): :math:`z_{k+1} = A z_k + B u_k`.

Both are fitted by ridge regression (:func:`fit_bilinear`, :func:`fit_linear`)
and read the levels back through :math:`\hat h = C z`, with :math:`C` from a
second ridge regression. Regressors are divided by their RMS before the fit
(and the weights mapped back afterwards), so the ridge penalty weighs every
observable alike whatever its units; no centring, so no intercept appears.

The pieces compose as in pykoopman (``observables + regressor``):

- *observables*: :class:`Elementwise` and :class:`RBF` families, each with a
  numpy and a CasADi evaluation, added with ``+`` into a :class:`Dictionary`
  (which adds on further families the same way);
- *regressor*: :class:`Ridge` (RMS-scaled ridge regression by SVD), or any
  object with the same ``fit(X, Y) -> W`` method;
- *realisation*: :func:`fit_bilinear` or :func:`fit_linear` turn observables
  and a regressor into a :class:`~quadtank.models.Model`.

Nothing is fixed to the four levels: a dictionary on ``n_x`` states gives a
model with ``n_x`` outputs, so the scalar examples of the theory chapter go
through the same code as the quadruple tank.

Modules of quadtank.koopman
---------------------------
- :mod:`quadtank.koopman.observables`: Observables: the functions a Koopman model lifts the levels with, and a
  dictionary of them.
- :mod:`quadtank.koopman.dictionaries`: The book's dictionaries: RBF centres, and the one constructor of a dictionary.
- :mod:`quadtank.koopman.spectra`: Spectral radii and Lyapunov rates of the corner matrices of a bilinear model.
- :mod:`quadtank.koopman.regression`: Regressors: ridge and the stability-constrained ridge.
- :mod:`quadtank.koopman.stability`: Stability of a bilinear model over the pump box: the worst spectral
  radius and the certificate.
- :mod:`quadtank.koopman.realisation`: Realisations: the bilinear and linear Koopman models and their fits.

Examples
--------
>>> import numpy as np
>>> h = np.random.default_rng(0).uniform(5, 15, (50, 4))
>>> d = Elementwise("h", lambda h, lib: h)
>>> d = d + Elementwise("sqrt", lambda h, lib: lib.sqrt(h))
>>> (d + RBF(kmeans_centres(h, 3), 20.0)).size
11
"""

from quadtank.koopman.dictionaries import (
    PAPER_M,
    dictionary,
    kmeans_centres,
    lifted_rank,
)
from quadtank.koopman.observables import (
    FAMILY_NAMES,
    FAMILY_SETS,
    PAPER_FAMILIES,
    PAPER_SIGMA,
    RBF,
    Dictionary,
    Elementwise,
    Observable,
)
from quadtank.koopman.realisation import FIT_THREADS, BilinearKoopman, LinearKoopman, fit_bilinear, fit_linear
from quadtank.koopman.regression import MAX_STABLE_OBSERVABLES, PAPER_ALPHA, Ridge, StableRidge, StableRidgeError, ridge
from quadtank.koopman.spectra import spectral_radius
from quadtank.koopman.stability import Certificate, certify, worst_spectral_radius

__all__ = [
    "PAPER_SIGMA",
    "Observable",
    "Elementwise",
    "RBF",
    "PAPER_FAMILIES",
    "FAMILY_SETS",
    "Dictionary",
    "FAMILY_NAMES",
    "PAPER_M",
    "kmeans_centres",
    "dictionary",
    "lifted_rank",
    "spectral_radius",
    "PAPER_ALPHA",
    "MAX_STABLE_OBSERVABLES",
    "ridge",
    "Ridge",
    "StableRidgeError",
    "StableRidge",
    "worst_spectral_radius",
    "Certificate",
    "certify",
    "BilinearKoopman",
    "LinearKoopman",
    "FIT_THREADS",
    "fit_bilinear",
    "fit_linear",
]
