"""Outputs: the trajectory file (HDF5, `trajectory`), the embeddable C bundle (`bundle`), and exports
for other programs (`formats`: csv, npz, mcap, gmr, amp, html; docs/exports.md)."""
