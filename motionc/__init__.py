"""motionc - an offline motion compiler: mocap clips to humanoid joint trajectories."""

__version__ = "0.1.0"
