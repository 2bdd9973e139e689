"""The per-frame solver: options, task model, HQP formulations, generated-code build, steppers
(interpreted / compiled), and the tracking passes over a clip. `motionc.solver.options` is light
(no casadi); everything else builds on CasADi."""
