"""What an identification experiment is set up with: its protocol, filter and models' settings."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from quadtank import koopman, plant
from quadtank.core.scales import Scale
from quadtank.core.validate import non_negative, non_negative_int, positive
from quadtank.data import dataset
from quadtank.models import pinn

__all__ = [
    "PROTOCOLS", "FILTERS", "STABILITY", "HORIZON_STEPS", "KoopmanConfig", "TABLE_II", "DEFAULT_KOOPMAN",
    "DEFAULT_FILTER", "Setup",
]

PROTOCOLS = ("paper", "holdout")

FILTERS = ("random_walk", "rts", "ekf", "none")

#: What :func:`fit_models` does about a bilinear model that is not proven stable over the input box: ``"off"`` keeps
#: it (the paper); ``"enforce"`` fits it again under the certificate's constraint, or falls back to
#: :data:`DEFAULT_KOOPMAN`, and refuses a record on which neither gives a certified model.
STABILITY = ("off", "enforce")

HORIZON_STEPS = 25  #: NMPC prediction horizon N_p (Table IV) [-]


@dataclass(frozen=True)
class KoopmanConfig:
    """Dictionary and regression settings of the Koopman models (Table II)."""

    m: int = koopman.PAPER_M  # RBF centres [-]
    sigma: float = koopman.PAPER_SIGMA  # RBF bandwidth [cm^2]
    alpha: float = koopman.PAPER_ALPHA  # ridge penalty of the dynamics [-]
    alpha_out: float | None = None  # ridge penalty of C; None means alpha [-]
    centres_seed: int = 0  # seed of the k-means centre selection [-]
    families: str = "paper"  # elementwise observables: "paper" (Section IV-A) or "torricelli" (h and sqrt|h|)

    def __post_init__(self):
        non_negative_int(self.m, "m")
        if self.families not in koopman.FAMILY_SETS:
            raise ValueError(f"families must be one of {sorted(koopman.FAMILY_SETS)}, got {self.families!r}")
        positive(self.sigma, "sigma")
        non_negative(self.alpha, "alpha")
        if self.alpha_out is not None:
            non_negative(self.alpha_out, "alpha_out")
        non_negative_int(self.centres_seed, "centres_seed")

    def output_regressor(self) -> koopman.Ridge | None:
        """The regressor of the output matrix ``C``: ``Ridge(alpha_out)``, or None (``Ridge(alpha)``) without one.

        Returns
        -------
        Ridge or None
            What :func:`quadtank.koopman.fit_bilinear` fits ``C`` with.
        """
        return None if self.alpha_out is None else koopman.Ridge(self.alpha_out)

    def dictionary(self, h_train) -> koopman.Dictionary:
        """The dictionary of these settings, with k-means centres from ``h_train``.

        Parameters
        ----------
        h_train : array_like, shape (n, 4)
            Training levels [cm].

        Returns
        -------
        Dictionary
            The lifting.
        """
        return koopman.dictionary(h_train, self.families, self.m, self.sigma, self.centres_seed)

    def describe(self) -> str:
        """A short label, e.g. ``"paper + 8 RBF (σ = 20.0), α = 8.8e-07"`` or ``"torricelli, α = 1.0e-08"``.

        Returns
        -------
        str
            The label.
        """
        rbf = f" + {self.m} RBF (σ = {self.sigma:.1f})" if self.m else ""
        return f"{self.families}{rbf}, α = {self.alpha:.1e}"


#: Table II's Koopman settings: the paper's 24 elementwise observables and 8 RBFs (sigma = 20, alpha = 8.8e-7).
TABLE_II = KoopmanConfig()

#: The default Koopman settings of :meth:`Setup.defaults`: h and sqrt|h| only, no RBF, chosen by the
#: Optuna study over dictionaries inside the training window of the paper's record (identification chapter).
DEFAULT_KOOPMAN = KoopmanConfig(m=0, alpha=1e-8, families="torricelli")

#: The default level estimates of :meth:`Setup.defaults`: the random-walk RTS smoother (offline, model-free).
DEFAULT_FILTER = "rts"


@dataclass(frozen=True)
class Setup:
    """Everything an identification run depends on besides the data."""

    protocol: str = "paper"  # "paper" or "holdout"
    filter: str = "random_walk"  # level estimates: "random_walk" (paper), "rts", "ekf" or "none"
    stride: int = 4  # data samples per model step (0.2 s) [-]
    koopman: KoopmanConfig = field(default_factory=KoopmanConfig)
    pinn: pinn.PINNConfig = field(default_factory=pinn.PINNConfig)
    linearization_voltage: tuple = (3.0, 3.0)  # equilibrium input of the linearisation [V]
    params: plant.QuadTankParams = plant.MINIMUM_PHASE
    stability: str = "off"  # a bilinear model not proven stable over the input box: "off" keeps it, "enforce" replaces it

    def __post_init__(self):
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {PROTOCOLS}, got {self.protocol!r}")
        if self.filter not in FILTERS:
            raise ValueError(f"filter must be one of {FILTERS}, got {self.filter!r}")
        if self.stability not in STABILITY:
            raise ValueError(f"stability must be one of {STABILITY}, got {self.stability!r}")
        if not isinstance(self.koopman, KoopmanConfig):
            raise ValueError(f"koopman must be a KoopmanConfig, got {type(self.koopman).__name__}")
        dataset.check_stride(self.stride)

    @classmethod
    def defaults(cls, protocol: str = "holdout", **overrides) -> Setup:
        """The package's default identification: RTS estimates, :data:`DEFAULT_KOOPMAN`, the collocation PINN, stability enforced.

        ``Setup()`` itself is the paper's setting (random-walk filter, Table II,
        the PINN scaled to its data and clipped); this is what
        ``quadtank identify`` runs with no options. The PINN is
        :data:`quadtank.models.pinn_config.COLLOCATION`: scaled to the operating box, not
        clipped, with the physics residual on collocation points over the box.

        Parameters
        ----------
        protocol : {"holdout", "paper"}
            Where the models are fitted and scored.
        **overrides
            Further fields to set.

        Returns
        -------
        Setup
            The setting.
        """
        return cls(**{"protocol": protocol, "filter": DEFAULT_FILTER, "koopman": DEFAULT_KOOPMAN,
                      "pinn": pinn.COLLOCATION, "stability": "enforce", **overrides})

    def fast(self) -> Setup:
        """The same setup with the PINN's short test schedule.

        The short test record cannot pin a bilinear model down over the whole
        input box, so the copy keeps whatever model it fits
        (``stability="off"``); its spectral radii are still reported.

        Returns
        -------
        Setup
            A copy with at most 150 Adam epochs, 50 L-BFGS iterations and
            2000 collocation points.
        """
        net = replace(self.pinn, adam_epochs=min(self.pinn.adam_epochs, 150),
                      lbfgs_iterations=min(self.pinn.lbfgs_iterations, 50), collocation=min(self.pinn.collocation, 2000))
        return replace(self, stability="off", pinn=net)

    def at(self, scale: Scale) -> Setup:
        """This setup at a scale: itself at the paper's, :meth:`fast` at the notebook tests'.

        Parameters
        ----------
        scale : Scale
            :data:`quadtank.core.scales.PAPER` or :data:`quadtank.core.scales.FAST`.

        Returns
        -------
        Setup
            The setting.
        """
        if not isinstance(scale, Scale):
            raise ValueError(f"scale must be a quadtank.core.scales.Scale, got {type(scale).__name__}")
        return self.fast() if scale.fast else self
