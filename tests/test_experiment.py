"""What an identification experiment is set up with (quadtank.sysid.experiment)."""

import numpy as np
import pytest

from quadtank.models import pinn
from quadtank.sysid import experiment


def test_setup_validation():
    with pytest.raises(ValueError, match="protocol"):
        experiment.Setup(protocol="insample")
    with pytest.raises(ValueError, match="filter"):
        experiment.Setup(filter="ukf")
    with pytest.raises(ValueError, match="alpha"):
        experiment.KoopmanConfig(alpha=-1.0)
    with pytest.raises(ValueError, match="m must"):
        experiment.KoopmanConfig(m=-1)
    with pytest.raises(ValueError, match="families"):
        experiment.KoopmanConfig(families="chebyshev")
    with pytest.raises(ValueError, match="stability"):
        experiment.Setup(stability="warn")
    with pytest.raises(ValueError, match="koopman"):
        experiment.Setup(koopman={"m": 2})
    assert experiment.KoopmanConfig(m=0, families="torricelli").dictionary(np.ones((10, 4))).size == 8


def test_defaults_are_the_rts_smoother_the_torricelli_dictionary_and_enforced_stability():
    d = experiment.Setup.defaults()
    assert (d.protocol, d.filter, d.stability) == ("holdout", "rts", "enforce")
    assert d.koopman == experiment.DEFAULT_KOOPMAN and d.koopman.m == 0 and d.koopman.families == "torricelli"
    assert experiment.Setup.defaults("paper", filter="ekf").filter == "ekf"
    assert d.pinn == pinn.COLLOCATION and d.pinn.scaling == "box" and d.pinn.collocation > 0
    # Setup() itself stays the paper's setting
    s = experiment.Setup()
    assert (s.filter, s.koopman, s.stability) == ("random_walk", experiment.TABLE_II, "off")
    assert s.pinn == pinn.PINNConfig() and s.pinn.scaling == "data" and s.pinn.collocation == 0
    fast = d.fast()
    assert fast.stability == "off" and fast.pinn.collocation == 2000 and fast.pinn.adam_epochs == 150
    assert s.fast().pinn.collocation == 0
