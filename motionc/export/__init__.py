"""Outputs: the trajectory file (HDF5, `trajectory`), the embeddable C bundle (`bundle`)."""
