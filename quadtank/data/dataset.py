"""The identification dataset (Section V-B).

A random step sequence drives both pumps for 5000 s; the plant is sampled
every 0.05 s. White Gaussian noise corrupts the inputs the pumps really
apply and the levels the sensors report. The dataset keeps all four signals
so that every later chapter can choose what it trains on and what it is
scored against.

The random draws come from one ``Generator(MT19937(seed))`` in a fixed
order: the step levels, then the input noise, then the sensor noise.
"""

from __future__ import annotations

import csv
import dataclasses
import io
from dataclasses import dataclass

import numpy as np

from quadtank import plant
from quadtank.core.files import atomic_write, open_regular
from quadtank.core.scales import Scale
from quadtank.core.validate import VOLTAGE_MAX, as_finite_array, nearest_index, non_negative, positive, positive_int
from quadtank.data import signals

__all__ = ["ExcitationConfig", "IdentificationData", "generate", "COLUMNS", "transitions", "block_average",
           "check_stride"]

#: CSV columns, in order.
COLUMNS = ("t", "v1_cmd", "v2_cmd", "v1", "v2", "h1_true", "h2_true", "h3_true", "h4_true", "h1", "h2", "h3", "h4")


@dataclass(frozen=True)
class ExcitationConfig:
    """Settings of the identification experiment (Section V-B)."""

    duration: float = 5000.0  # length of the record [s]
    dt: float = 0.05  # sampling period [s]
    hold: float = 50.0  # switching period of the steps [s]
    v_low: float = 0.0  # lowest pump voltage [V]
    v_high: float = 6.0  # highest pump voltage [V]
    h0: tuple = plant.P_MINUS.h  # initial levels [cm]
    sigma_u: float = 0.1  # input noise standard deviation [V]
    sigma_y: float = 0.1  # sensor noise standard deviation [cm]
    split: float = 2500.0  # end of the training window [s]
    seed: int = 100  # seed of the MT19937 generator [-]

    def __post_init__(self):
        for name in ("duration", "dt", "hold"):
            positive(getattr(self, name), name)
        for name in ("sigma_u", "sigma_y"):
            non_negative(getattr(self, name), name)
        if not VOLTAGE_MAX >= self.v_high > self.v_low >= 0:
            raise ValueError(f"v_low/v_high must satisfy 0 <= v_low < v_high <= {VOLTAGE_MAX:g} V, "
                             f"got {self.v_low}, {self.v_high}")
        if not 0 < self.split < self.duration:
            raise ValueError(f"split must lie inside (0, duration), got {self.split}")
        h0 = as_finite_array(self.h0, "h0", last=4)
        if h0.shape != (4,) or np.any(h0 < 0):
            raise ValueError("h0 must hold four non-negative levels")
        object.__setattr__(self, "h0", tuple(float(x) for x in h0))
        signals.make_rng(self.seed)  # validates the seed
        n = self.duration / self.dt
        if abs(n - round(n)) > 1e-9:
            raise ValueError(f"duration must be a whole number of samples of dt, got {self.duration}/{self.dt}")

    @property
    def n_samples(self) -> int:
        """Samples in the record, both ends included (100001 at paper scale)."""
        return int(round(self.duration / self.dt)) + 1

    @classmethod
    def fast(cls, **overrides) -> ExcitationConfig:
        """A 600 s record for the notebook tests; never used for a quoted number.

        Parameters
        ----------
        **overrides
            Fields to set as well.

        Returns
        -------
        ExcitationConfig
            The settings.
        """
        return cls(**{"duration": 600.0, "split": 300.0, **overrides})

    @classmethod
    def at(cls, scale: Scale, **overrides) -> ExcitationConfig:
        """Section V-B's experiment at a scale: the paper's 3000 s record, or the 600 s test record.

        Parameters
        ----------
        scale : Scale
            :data:`quadtank.core.scales.PAPER` or :data:`quadtank.core.scales.FAST`.
        **overrides
            Fields to set as well (for example ``seed``).

        Returns
        -------
        ExcitationConfig
            The settings.
        """
        if not isinstance(scale, Scale):
            raise ValueError(f"scale must be a quadtank.core.scales.Scale, got {type(scale).__name__}")
        return cls.fast(**overrides) if scale.fast else cls(**overrides)


@dataclass(frozen=True)
class IdentificationData:
    """One identification record. Arrays share the time axis ``t``.

    ``v_cmd`` is what the excitation commands, ``v`` what the pumps apply
    (noisy, clipped to the voltage range), ``h_true`` the plant's levels and
    ``h`` what the sensors report (noisy, clipped at zero).
    """

    t: np.ndarray  # time [s], shape (n,)
    v_cmd: np.ndarray  # commanded voltages [V], shape (n, 2)
    v: np.ndarray  # applied voltages [V], shape (n, 2)
    h_true: np.ndarray  # true levels [cm], shape (n, 4)
    h: np.ndarray  # measured levels [cm], shape (n, 4)
    split: float  # end of the training window [s]

    def __post_init__(self):
        t = as_finite_array(self.t, "t")
        if t.ndim != 1 or t.size < 2:
            raise ValueError(f"t must be a 1-D time axis of at least two samples, got shape {t.shape}")
        steps = np.diff(t)
        if not np.all(steps > 0):
            raise ValueError("t must increase from sample to sample (is the record in reverse order?)")
        if np.ptp(steps) > 1e-6 * steps.mean():
            raise ValueError(f"t must be a uniform grid, got steps from {steps.min():g} to {steps.max():g} s")
        n = t.shape[0]
        for name, cols in (("v_cmd", 2), ("v", 2), ("h_true", 4), ("h", 4)):
            arr = as_finite_array(getattr(self, name), name, last=cols)
            if arr.shape != (n, cols):
                raise ValueError(f"{name} must have shape ({n}, {cols}), got {arr.shape}")
            if np.any(arr < 0):
                raise ValueError(f"{name} must be non-negative (levels and voltages), got a minimum of {arr.min():g}")
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "t", t)
        split = float(self.split)
        if not np.isfinite(split) or not t[0] <= split <= t[-1]:
            raise ValueError(f"split must lie inside the record [{t[0]:g}, {t[-1]:g}] s, got {self.split!r}")

    @property
    def dt(self) -> float:
        """Sampling period [s]."""
        return float(self.t[1] - self.t[0])

    def index(self, time_s: float) -> int:
        """Index of the sample nearest to ``time_s``.

        Parameters
        ----------
        time_s : float
            Time [s].

        Returns
        -------
        int
            The index into :attr:`t`.

        Examples
        --------
        >>> data = generate(ExcitationConfig(duration=100.0, split=50.0))
        >>> data.index(data.split)
        1000
        """
        return nearest_index(self.t, time_s)

    @property
    def n_train(self) -> int:
        """Samples of the training window, ``0 <= t <= split`` (both ends included)."""
        return self.index(self.split) + 1

    def window(self, start: float, stop: float) -> IdentificationData:
        """The samples with ``start <= t <= stop`` (both ends included).

        Parameters
        ----------
        start, stop : float
            Window ends [s].

        Returns
        -------
        IdentificationData
            The samples inside, with the same ``split``.
        """
        eps = 1e-9 * max(1.0, abs(stop))
        mask = (self.t >= start - eps) & (self.t <= stop + eps)
        if mask.sum() < 2:
            raise ValueError(f"start/stop: window [{start}, {stop}] holds fewer than two samples")
        return IdentificationData(self.t[mask], self.v_cmd[mask], self.v[mask], self.h_true[mask], self.h[mask], self.split)

    @property
    def train(self) -> IdentificationData:
        """Training window, ``0 <= t <= split`` (0–2500 s)."""
        return self.window(self.t[0], self.split)

    @property
    def validation(self) -> IdentificationData:
        """Validation window, ``split <= t <= end`` (2500–5000 s)."""
        return self.window(self.split, self.t[-1])

    def to_array(self) -> np.ndarray:
        """All signals as one ``(n, 13)`` array in :data:`COLUMNS` order."""
        return np.column_stack([self.t, self.v_cmd, self.v, self.h_true, self.h])

    def to_csv(self, path) -> None:
        """Write the record as CSV with a header; the file appears atomically.

        Parameters
        ----------
        path : str or os.PathLike
            File to write.
        """
        with atomic_write(path, "w") as fh:
            writer = csv.writer(fh)
            writer.writerow(COLUMNS)
            writer.writerows(np.char.mod("%.10g", self.to_array()).tolist())

    @classmethod
    def from_csv(cls, path, split: float = ExcitationConfig.split) -> IdentificationData:
        """Read a record written by :meth:`to_csv`.

        Parameters
        ----------
        path : str or os.PathLike
            CSV file with the header :data:`COLUMNS`.
        split : float
            End of the training window [s].

        Returns
        -------
        IdentificationData
            The record.
        """
        try:
            with open_regular(path, "path") as raw, io.TextIOWrapper(raw, newline="") as fh:
                rows = list(csv.reader(fh))
        except (OSError, UnicodeDecodeError, csv.Error) as exc:
            raise ValueError(f"path: cannot read {path}: {exc}") from None
        if not rows or tuple(rows[0]) != COLUMNS:
            raise ValueError(f"path: {path} is not an identification record: expected the columns "
                             f"{','.join(COLUMNS)}, got {','.join(rows[0]) if rows else 'an empty file'}")
        body = rows[1:]
        for i, row in enumerate(body, start=2):
            if len(row) != len(COLUMNS):
                raise ValueError(f"path: {path} line {i} has {len(row)} of {len(COLUMNS)} columns (truncated?)")
        try:
            a = np.array(body, dtype=float).reshape(-1, len(COLUMNS))
        except ValueError:
            raise ValueError(f"path: {path} holds a value that is not a number") from None
        if a.shape[0] < 2:
            raise ValueError(f"path: {path} holds {a.shape[0]} samples; a record needs at least two")
        try:
            data = cls(a[:, 0], a[:, 1:3], a[:, 3:5], a[:, 5:9], a[:, 9:13], a[0, 0])
        except ValueError as exc:
            raise ValueError(f"path: {path}: {exc}") from None
        if not a[0, 0] < split < a[-1, 0]:
            raise ValueError(f"split: {split:g} s must lie strictly inside the record of {path} "
                             f"({a[0, 0]:g} to {a[-1, 0]:g} s)")
        return dataclasses.replace(data, split=float(split))


def generate(config: ExcitationConfig = ExcitationConfig(),
             params: plant.QuadTankParams = plant.MINIMUM_PHASE) -> IdentificationData:
    """Run the identification experiment of Section V-B.

    Parameters
    ----------
    config : ExcitationConfig
        The experiment's settings and seed.
    params : QuadTankParams
        The plant.

    Returns
    -------
    IdentificationData
        The record.

    Examples
    --------
    >>> data = generate(ExcitationConfig(duration=100.0, split=50.0))
    >>> data.h.shape, float(data.train.t[-1]), float(data.validation.t[0])
    ((2001, 4), 50.0, 50.0)
    """
    rng = signals.make_rng(config.seed)
    n = config.n_samples
    t = np.arange(n) * config.dt
    v_cmd = signals.random_steps(rng, n, config.dt, config.hold, config.v_low, config.v_high)
    v = signals.add_noise(rng, v_cmd, config.sigma_u, config.v_low, config.v_high)
    h_true = plant.simulate(config.h0, v[:-1], config.dt, params)
    h = signals.add_noise(rng, h_true, config.sigma_y, low=0.0)
    return IdentificationData(t, v_cmd, v, h_true, h, config.split)


def block_average(u, stride: int) -> np.ndarray:
    """Mean of ``u`` over consecutive blocks of ``stride`` samples (a trailing partial block is dropped).

    This is the input a model sampled every ``stride`` data periods sees: the
    zero-order-hold value equivalent, to first order, to the varying input
    the plant really received over the block.

    Parameters
    ----------
    u : array_like, shape (n, ...)
        Samples.
    stride : int
        Samples per block.

    Returns
    -------
    numpy.ndarray, shape (n // stride, ...)
        The block means.

    Examples
    --------
    >>> block_average(np.arange(10.0).reshape(5, 2), 2)
    array([[1., 2.],
           [5., 6.]])
    """
    stride = check_stride(stride)
    u = as_finite_array(u, "u")
    n = (u.shape[0] // stride) * stride
    return u[:n].reshape((-1, stride) + u.shape[1:]).mean(axis=1)


def transitions(h, u, stride: int = 1):
    """Every transition ``(h_k, mean(u_k..u_{k+stride-1}), h_{k+stride})`` of a record.

    All ``n - stride`` starting samples are used, so a model of period
    ``stride * dt`` is fitted on every data sample, not one in ``stride``.

    Parameters
    ----------
    h : array_like, shape (n, n_x)
        Levels (or any states) at the data period.
    u : array_like, shape (n, m) or (n - 1, m)
        Inputs; ``u[k]`` is applied over ``[t_k, t_{k+1})``.
    stride : int
        Samples per model step.

    Returns
    -------
    h0, u_bar, h1 : numpy.ndarray
        Shapes ``(n - stride, n_x)``, ``(n - stride, m)``, ``(n - stride, n_x)``.

    Examples
    --------
    >>> h0, ub, h1 = transitions(np.arange(5.0)[:, None], np.arange(5.0)[:, None], 2)
    >>> h0.ravel(), ub.ravel(), h1.ravel()
    (array([0., 1., 2.]), array([0.5, 1.5, 2.5]), array([2., 3., 4.]))
    """
    stride = check_stride(stride)
    h = as_finite_array(h, "h")
    u = as_finite_array(u, "u")
    if h.ndim != 2 or u.ndim != 2 or u.shape[0] not in (h.shape[0], h.shape[0] - 1):
        raise ValueError(f"h and u must have shapes (n, n_x) and (n or n-1, m), got {h.shape} and {u.shape}")
    n = h.shape[0] - stride
    if n < 1:
        raise ValueError(f"stride: a record of {h.shape[0]} samples has no transition of {stride} samples")
    c = np.cumsum(np.vstack([np.zeros((1, u.shape[1])), u[: h.shape[0] - 1]]), axis=0)
    u_bar = (c[stride: stride + n] - c[:n]) / stride
    return h[:n], u_bar, h[stride: stride + n]


def check_stride(stride) -> int:
    """Data samples per model step, checked: a positive integer.

    Parameters
    ----------
    stride : int
        Value to check.

    Returns
    -------
    int
        ``stride``.
    """
    return positive_int(stride, "stride")
