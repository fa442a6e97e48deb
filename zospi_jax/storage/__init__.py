"""Reading and writing files: full-state checkpoints, saved policies (and the old layouts), provenance, atomic writes, TensorBoard events and a run folder's outputs."""
