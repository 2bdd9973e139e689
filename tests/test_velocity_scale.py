"""`[solver] velocity_scale`: the tracker's joint velocity bounds are the limits times the scale."""

from __future__ import annotations

import numpy as np

from motionc.layout import pack
from motionc.robot import SIDES, load_robot
from motionc.solver.backends import stepper
from motionc.solver.options import SolverOptions


def _far_target() -> np.ndarray:
    """(1, 30) targets far from Ruina's calibration pose (root frame, m)."""
    return pack({s: np.array([[0.45, 0.25 if s == "left" else -0.25, 0.35]]) for s in SIDES},
                {s: np.eye(3)[None] for s in SIDES},
                {s: np.array([[0.15, 0.35 if s == "left" else -0.35, 0.1]]) for s in SIDES})


def test_velocity_bounds_scale():
    """One frame towards a far target: each joint moves at most limit x dt x scale; the unscaled run
    (vscale 1 given) is held to the limits, the options' scale (vscale None) lets the arm move farther."""
    r = load_robot("ruina")
    st = stepper(r, SolverOptions.from_robot(r, velocity_scale=3.0), backend="interpreted")
    q0 = r.q_calibration.copy()
    T = _far_target()
    dt = 0.01
    step1 = np.abs(st.run(q0, T, dt, 1.0)[0] - q0) / (r.limits.velocity * dt)
    step3 = np.abs(st.run(q0, T, dt)[0] - q0) / (r.limits.velocity * dt)
    assert step1.max() <= 1.0 + 1e-9 and step1.max() > 0.99  # bound by the limits, and at them
    assert step3.max() <= 3.0 + 1e-9 and step3.max() > 1.5  # the scaled bounds let it go farther


def test_ramps_use_the_tracker_bound():
    """The repair's ramps (`solver.ramps`) treat a step as a jump only beyond the tracker's bound: a step
    of 2 velocity limits is left as it is with velocity_scale 3, and ramped with the paper's bound."""
    from dataclasses import replace

    from motionc.solver.backends import InterpretedStepper
    from motionc.solver.ramps import ramps

    r = load_robot("ruina")
    st3 = stepper(r, SolverOptions.from_robot(r, velocity_scale=3.0), backend="interpreted")
    st1 = InterpretedStepper(r, replace(st3.opts, velocity_scale=1.0), hqp=st3.hqp)
    dt, N = 0.01, 20
    Q = np.tile(r.q_calibration, (N, 1))
    Q[N // 2:, 0] += 2.0 * r.limits.velocity[0] * dt  # one step of two limits at frame N/2
    T = np.repeat(_far_target(), N, axis=0)
    none = np.zeros(N, dtype=bool)
    kept = ramps(st3, T, (Q, none, none, none), 1, dt, 1e-3, place=False)
    assert np.array_equal(kept.q, Q) and not kept.repaired.any()
    ramped = ramps(st1, T, (Q, none, none, none), 1, dt, 1e-3, place=False)
    assert ramped.repaired.any() and np.abs(np.diff(ramped.q[:, 0])).max() <= r.limits.velocity[0] * dt * (1 + 1e-9)
