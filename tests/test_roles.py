"""The Controller and Estimator protocols (quadtank.core.roles)."""

import numpy as np

from quadtank.core import roles


def test_protocols_check_members_not_ancestry():
    class Mine:
        name, dt, preview = "mine", 0.2, 0

        def reset(self, h, u):
            pass

        def control(self, h_est, u_prev, r_window):
            return roles.Decision(np.zeros(2))

    class Filter:
        name, x = "f", np.zeros(4)

        def step(self, z, u):
            return np.asarray(z)

    assert isinstance(Mine(), roles.Controller) and not isinstance(Mine(), roles.Estimator)
    assert isinstance(Filter(), roles.Estimator) and not isinstance(Filter(), roles.Controller)
    d = roles.Decision(np.ones(2))
    assert d.success and d.status == "ok" and d.iterations == 0
