r"""The paper's simulation study (section 4), built from the library's parts.

- Plant: :meth:`Planar2R.paper` (Table 1), rho = (1.5, 0.64, 0.4), rho_hat(0) = 0.
- Gains (Table 2): gamma = 0.04, Gamma = 80 I, Lambda and K_D from the true model.
- Stiffness: K(t) = diag(5 + 4 sin(pi t), 5 - 4 cos(pi t)) [Nm/rad].
- Desired motion (39): q_d = (pi/4 + pi/6 sin 2 pi t, -pi/4 + pi/5 sin 2 pi t) for t <= 6 s,
  (pi/4, -pi/4) after.
- Loads (40): tau_e = (5, -5) Nm on 10 < t <= 14 s (``load_sign=-1`` flips it: SPEC
  section 4's sign ambiguity).
- Unstated, SPEC defaults: horizon 20 s, q(0) = q_d(0), dq(0) = 0, RK4 at 1 kHz with the
  controller at every stage.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .controllers import MRAC, ImpedanceTask, comparison_controller
from .models import Planar2R
from .profiles import Constant, Diagonal, Piecewise, Sinusoid, Step

#: Numbers the paper reports (section 4), for side-by-side tables.
PAPER_RMSE = {"mrac": (0.416, 0.494), "comparison": (0.865, 1.337)}
HORIZON = 20.0
DT = 1e-3
LOAD_WINDOW = (10.0, 14.0)
TRACKING_END = 6.0


def paper_stiffness() -> Diagonal:
    """K(t) of Table 2."""
    return Diagonal(Sinusoid([5.0, 5.0], [4.0, 4.0], np.pi, [0.0, -np.pi / 2]))


def paper_trajectory() -> Piecewise:
    """q_d(t) of (39)."""
    moving = Sinusoid([np.pi / 4, -np.pi / 4], [np.pi / 6, np.pi / 5], 2 * np.pi)
    return Piecewise((TRACKING_END,), (moving, Constant([np.pi / 4, -np.pi / 4])))


def paper_load(sign: float = 1.0) -> Piecewise:
    """tau_e(t) of (40); ``sign = -1`` is the opposite reading."""
    return Step(sign * np.array([5.0, -5.0]), *LOAD_WINDOW)


@dataclass(frozen=True)
class PaperScenario:
    """Everything needed to run section 4 with one controller."""

    plant: Planar2R
    task: ImpedanceTask
    load: Piecewise
    horizon: float = HORIZON
    dt: float = DT

    def mrac(self, **kw) -> MRAC:
        return MRAC.paper(self.plant, **kw)

    def comparison(self):
        return comparison_controller(self.plant, gamma=0.04)

    def run(self, controller, **kw):
        from .simulation import simulate

        kw.setdefault("horizon", self.horizon)
        kw.setdefault("dt", self.dt)
        return simulate(self.plant, controller, self.task, self.load, **kw)


def paper_scenario(load_sign: float = 1.0) -> PaperScenario:
    plant = Planar2R.paper()
    task = ImpedanceTask(paper_trajectory(), paper_stiffness())
    return PaperScenario(plant, task, paper_load(load_sign))
