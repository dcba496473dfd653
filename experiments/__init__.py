"""Declarative experiment definitions (TOML), installed as ``udesmc.experiments``.

Each ``*.toml`` file here defines one paper artifact or study: its runs, its
parameters and the paper's numbers to compare with.  Load one with
:func:`udesmc.reproduce.definitions.load`.
"""
