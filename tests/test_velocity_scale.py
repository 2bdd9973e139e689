"""`[solver] velocity_scale`: the tracker's joint velocity bounds are the limits times the scale."""

from __future__ import annotations

import numpy as np

from motionc.layout import pack
from motionc.robot import SIDES, load_robot
from motionc.solver.backends import stepper
from motionc.solver.options import SolverOptions


def test_velocity_bounds_scale():
    """One frame towards a far target: each joint moves at most limit x dt x scale; the unscaled run
    (vscale 1 given) is held to the limits, the options' scale (vscale None) lets the arm move farther."""
    r = load_robot("ruina")
    st = stepper(r, SolverOptions.from_robot(r, velocity_scale=3.0), backend="interpreted")
    q0 = r.q_calibration.copy()
    T = pack({s: np.array([[0.45, 0.25 if s == "left" else -0.25, 0.35]]) for s in SIDES},
             {s: np.eye(3)[None] for s in SIDES},
             {s: np.array([[0.15, 0.35 if s == "left" else -0.35, 0.1]]) for s in SIDES})
    dt = 0.01
    step1 = np.abs(st.run(q0, T, dt, 1.0)[0] - q0) / (r.limits.velocity * dt)
    step3 = np.abs(st.run(q0, T, dt)[0] - q0) / (r.limits.velocity * dt)
    assert step1.max() <= 1.0 + 1e-9 and step1.max() > 0.99  # bound by the limits, and at them
    assert step3.max() <= 3.0 + 1e-9 and step3.max() > 1.5  # the scaled bounds let it go farther
