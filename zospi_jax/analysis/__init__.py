"""Analysis and tools on trained policies and runs: greedy evaluation, ``zospi eval``/``render``/``compare``, statistics with intervals, plots and per-env diagnostics."""
