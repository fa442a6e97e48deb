"""The Python that runs a program around the core: the chunked run driver, populations, sweeps, ``train``, the static/traced split of members, and the benchmark of a training config."""
