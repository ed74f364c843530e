r"""Reference trajectories for the closed-loop scenarios (Section V-G).

A reference is any callable ``r(t) -> (..., 2)`` that maps an array of
times [s] to set-points for :math:`h_1, h_2` [cm] (or ``(..., 4)`` when the
upper tanks are weighted too). The two scenarios of the paper:

- :func:`step_cascade`: :math:`r_1` takes 12, 15, 10, 14, 16 cm and
  :math:`r_2` takes 16, 14, 10, 15, 12 cm, each held for 200 s (the last
  value is held on to the end of the run);
- :func:`sinusoid`: :math:`r_1 = r_2 = 12 + 3 \sin(2\pi t / 400)`.

:class:`Steps` and :class:`Sinusoid` build others of the same kind, and
:data:`SCENARIOS` names the paper's two.

Examples
--------
>>> step_cascade(np.array([0.0, 250.0, 1499.8]))
array([[12., 16.],
       [15., 14.],
       [16., 12.]])
>>> bool(np.allclose(sinusoid(100.0), [15.0, 15.0]))
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadtank.core.validate import as_finite_array, positive

__all__ = [
    "Steps", "Sinusoid", "step_cascade", "sinusoid", "plateaus", "long_steps", "SCENARIOS", "scenario", "TIME_MAX",
    "evaluate",
]


#: Latest time a sinusoid is evaluated at [s]: 30 years, where its phase still has 10 digits.
TIME_MAX = 1e9


def _times(t) -> np.ndarray:
    return as_finite_array(t, "t")


@dataclass(frozen=True)
class Steps:
    """Piecewise-constant set-points: row ``j`` of ``levels`` from ``j * hold`` seconds on."""

    levels: tuple  # set-points, one row per segment: ((r1, r2), ...) [cm]
    hold: float = 200.0  # duration of each segment [s]

    def __post_init__(self):
        lv = as_finite_array(self.levels, "levels")
        if lv.ndim != 2 or lv.shape[0] < 1 or lv.shape[1] not in (2, 4):
            raise ValueError(f"levels must have shape (n, 2) or (n, 4), got {lv.shape}")
        if np.any(lv < 0):
            raise ValueError(f"levels must be non-negative water levels [cm], got a minimum of {lv.min()}")
        positive(self.hold, "hold")

    def __call__(self, t) -> np.ndarray:
        t = _times(t)
        lv = np.asarray(self.levels, dtype=float)
        # clipped before the cast: a time past int64's range stays on the last segment
        idx = np.clip(np.floor(t / self.hold), 0, lv.shape[0] - 1).astype(int)
        return lv[idx]


@dataclass(frozen=True)
class Sinusoid:
    """``offset + amplitude sin(2 pi t / period + phase)`` on every channel."""

    offset: float = 12.0  # mean level [cm]
    amplitude: float = 3.0  # amplitude [cm]
    period: float = 400.0  # period [s]
    phase: tuple = (0.0, 0.0)  # phase of each channel [rad]

    def __post_init__(self):
        positive(self.period, "period")
        as_finite_array([self.offset, self.amplitude], "offset/amplitude")
        if self.offset - abs(self.amplitude) < 0:
            raise ValueError(f"offset/amplitude: the set-point goes below 0 cm (offset {self.offset}, "
                             f"amplitude {self.amplitude})")
        ph = as_finite_array(self.phase, "phase")
        if ph.ndim != 1 or ph.shape[0] not in (2, 4):
            raise ValueError(f"phase must have 2 or 4 entries, got {ph.shape}")

    def __call__(self, t) -> np.ndarray:
        t = _times(t)[..., None]
        if t.size and np.abs(t).max() > TIME_MAX:  # the phase would have no significant digit left
            raise ValueError(f"t: a sinusoid's times lie within {TIME_MAX:g} s of 0, got {np.abs(t).max():.4g} s")
        return self.offset + self.amplitude * np.sin(2 * np.pi * t / self.period + np.asarray(self.phase, dtype=float))


#: The step cascade of Section V-G.
step_cascade = Steps(levels=((12.0, 16.0), (15.0, 14.0), (10.0, 10.0), (14.0, 15.0), (16.0, 12.0)), hold=200.0)
#: The MIMO sinusoid of Section V-G.
sinusoid = Sinusoid()

#: Ten set-point pairs in [6, 18] cm, each held 150 s: the robustness chapter's reference (every pair is a
#: steady state of the nominal plant with both pumps between 1 and 4.7 V).
plateaus = Steps(levels=((9.0, 13.0), (14.0, 10.0), (7.0, 8.0), (16.0, 15.0), (11.0, 17.0), (17.0, 12.0), (8.0, 11.0),
                         (13.0, 16.0), (15.0, 7.0), (12.0, 12.0)), hold=150.0)

#: The step cascade's set-points, each held 600 s: the non-minimum-phase chapter's reference (every pair is a
#: steady state of the non-minimum-phase plant with both pumps between 2 and 4.6 V; its zero at 0.013 rad/s leaves
#: no controller the speed to settle within the cascade's 200 s).
long_steps = Steps(levels=step_cascade.levels, hold=600.0)

#: The scenarios by their command-line names: the paper's two, the robustness chapter's plateaus and the
#: non-minimum-phase chapter's long steps.
SCENARIOS = {"steps": step_cascade, "sine": sinusoid, "plateaus": plateaus, "long_steps": long_steps}


def scenario(name: str):
    """The reference of a named scenario (``"steps"``, ``"sine"``, ``"plateaus"`` or ``"long_steps"``).

    Parameters
    ----------
    name : {"steps", "sine", "plateaus", "long_steps"}
        Scenario name.

    Returns
    -------
    callable
        The reference ``r(t)``.
    """
    if name not in SCENARIOS:
        raise ValueError(f"scenario must be one of {tuple(SCENARIOS)}, got {name!r}")
    return SCENARIOS[name]


def evaluate(reference, t) -> np.ndarray:
    """``reference(t)`` checked: finite, non-negative, shape ``(len(t), 2)`` or ``(len(t), 4)``.

    Parameters
    ----------
    reference : callable
        ``r(t) -> (len(t), 2)`` or ``(len(t), 4)``.
    t : array_like
        Times [s].

    Returns
    -------
    numpy.ndarray
        The checked set-points [cm].
    """
    t = _times(t)
    try:
        r = np.asarray(reference(t), dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"reference could not be evaluated on an array of times: {exc}") from exc
    if r.shape not in ((t.shape[0], 2), (t.shape[0], 4)):
        raise ValueError(f"reference(t) must have shape ({t.shape[0]}, 2) or ({t.shape[0]}, 4), got {r.shape}")
    if not np.all(np.isfinite(r)):
        raise ValueError("reference must be finite (no NaN or inf)")
    if np.any(r < 0):
        raise ValueError(f"reference: set-points are water levels and must be non-negative, got {r.min():.4g} cm")
    return r
