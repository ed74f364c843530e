"""The PINN's settings (Table II), its collocation variant and its training history: plain data, no torch."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from quadtank.core import scales
from quadtank.core.validate import as_finite_array, non_negative, non_negative_int, positive, positive_int

__all__ = ["PINNConfig", "PINNScaling", "TrainingHistory", "RESIDUALS", "PRECISIONS", "SCALINGS", "U_BOX", "COLLOCATION",
           "TRAINING_THREADS"]

RESIDUALS = ("rk4", "euler")
PRECISIONS = ("float32", "bfloat16")
SCALINGS = ("data", "box")
#: The operating box's inputs [V] (the NMPC's bounds).
U_BOX = (0.0, 6.0)
#: Torch and BLAS threads of a training, whatever the machine: the same weights on any core count.
TRAINING_THREADS = 1


@dataclass(frozen=True, eq=False)
class PINNScaling:
    """How a PINN scales what it reads and predicts: the levels' and inputs' ranges and the increments' RMS.

    The network reads ``(h - x_low) / (x_high - x_low)`` and
    ``(u - u_low) / (u_high - u_low)`` and predicts the scaled increment in
    units of ``kappa``.
    """

    x_low: np.ndarray  # lower end of the levels' range, (4,) [cm]
    x_high: np.ndarray  # upper end of the levels' range, (4,) [cm]
    u_low: np.ndarray  # lower end of the inputs' range, (2,) [V]
    u_high: np.ndarray  # upper end of the inputs' range, (2,) [V]
    kappa: float  # RMS of the scaled training increments [-]

    def __post_init__(self):
        for name, n in (("x_low", 4), ("x_high", 4), ("u_low", 2), ("u_high", 2)):
            value = as_finite_array(getattr(self, name), name, last=n)
            if value.shape != (n,):
                raise ValueError(f"{name} must hold {n} numbers, got shape {value.shape}")
            object.__setattr__(self, name, value)
        if np.any(self.x_high <= self.x_low):
            raise ValueError("x_high must exceed x_low in every tank")
        if np.any(self.u_high <= self.u_low):
            raise ValueError("u_high must exceed u_low for every input")
        object.__setattr__(self, "kappa", positive(self.kappa, "kappa"))


@dataclass(frozen=True)
class PINNConfig:
    """Architecture, loss weights and schedule of the PINN (Table II)."""

    hidden_layers: int = 4  # hidden layers [-]
    width: int = 48  # neurons per hidden layer [-]
    adam_epochs: int = 4000  # full-batch Adam iterations [-]
    lbfgs_iterations: int = 4000  # L-BFGS iterations [-]
    learning_rate: float = 1e-3  # Adam step size [-]
    w_data: float = 1.0  # weight of the data term [-]
    w_phys: float = 1.0  # weight of the physics residual [-]
    w_ic: float = 0.1  # weight of the initial-condition term [-]
    residual: str = "rk4"  # discretisation of the physics residual: "rk4" or "euler"
    seed: int = field(default_factory=scales.pinn_seed)  # initial weights, collocation draw (QUADTANK_PINN_SEED, else 0) [-]
    precision: str = "float32"  # arithmetic of the Adam epochs: "float32" or "bfloat16" (L-BFGS: float32) [-]
    scaling: str = "data"  # "data": min-max of the training data, predictions clipped to it; "box": the operating box
    collocation: int = 0  # physics-residual points drawn uniformly over the operating box (0: data points only) [-]
    box_margin: float = 1.5  # top of the operating box per tank: this times its largest training level (bottom 0) [-]

    def __post_init__(self):
        for name in ("hidden_layers", "width"):
            positive_int(getattr(self, name), name)
        for name in ("adam_epochs", "lbfgs_iterations"):
            non_negative_int(getattr(self, name), name)
        positive(self.learning_rate, "learning_rate")
        for name in ("w_data", "w_phys", "w_ic"):
            non_negative(getattr(self, name), name)
        if self.w_data + self.w_phys == 0:
            raise ValueError("w_data and w_phys must not both be zero")
        if self.residual not in RESIDUALS:
            raise ValueError(f"residual must be one of {RESIDUALS}, got {self.residual!r}")
        if self.precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {self.precision!r}")
        non_negative_int(self.seed, "seed")
        if self.scaling not in SCALINGS:
            raise ValueError(f"scaling must be one of {SCALINGS}, got {self.scaling!r}")
        non_negative_int(self.collocation, "collocation")
        positive(self.box_margin, "box_margin")
        if self.box_margin < 1.0:
            raise ValueError(f"box_margin must be at least 1 (the box covers the data), got {self.box_margin}")
        if self.collocation and self.w_phys == 0:
            raise ValueError("collocation: collocation points need w_phys > 0")
        if self.collocation and self.scaling != "box":
            raise ValueError("collocation: collocation points cover the operating box and need scaling='box'")

    @classmethod
    def fast(cls, **overrides) -> PINNConfig:
        """A short schedule for the notebook tests; never used for a quoted number.

        Parameters
        ----------
        **overrides
            Fields to set as well.

        Returns
        -------
        PINNConfig
            The settings.
        """
        return cls(**{"adam_epochs": 150, "lbfgs_iterations": 50, **overrides})


#: The collocation PINN: box scaling, no clipping, the physics residual on 10 000 points over the box,
#: 500 Adam epochs, at most 2000 L-BFGS iterations.
COLLOCATION = PINNConfig(scaling="box", collocation=10000, adam_epochs=500, lbfgs_iterations=2000)


@dataclass
class TrainingHistory:
    """Loss per Adam epoch and per L-BFGS function evaluation."""

    adam: dict = field(default_factory=lambda: {"total": [], "data": [], "phys": [], "ic": []})
    lbfgs: dict = field(default_factory=lambda: {"total": [], "data": [], "phys": [], "ic": []})
    adam_seconds: float = 0.0
    lbfgs_seconds: float = 0.0
    lbfgs_iterations: int = 0

    def as_dict(self) -> dict:
        """Plain dict of the history (for JSON).

        Returns
        -------
        dict
            The fields.
        """
        return asdict(self)
