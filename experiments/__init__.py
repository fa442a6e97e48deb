"""Scripts that reproduce the paper's figures, the locomotion table and the benchmarks.

Each runs from the repository root as ``python -m experiments.<name> --help``.
"""
