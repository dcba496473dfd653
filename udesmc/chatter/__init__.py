"""``udesmc chatter``: each unmodelled effect x each law, measured and predicted; the trade-off fronts.

:mod:`~udesmc.chatter.plan` (the definition and typed jobs), :mod:`~udesmc.chatter.running`
(workers, classification), :mod:`~udesmc.chatter.rig_loop` and :mod:`~udesmc.chatter.prediction`
(describing function, LPRS, sampled-loop predictions), :mod:`~udesmc.chatter.biased` (relay
cycles with a bias), :mod:`~udesmc.chatter.lagged_loop` (the Sec. 5 plant with lag and delay),
:mod:`~udesmc.chatter.report`, :mod:`~udesmc.chatter.fronts`, :mod:`~udesmc.chatter.fronts_analysis`
and :mod:`~udesmc.chatter.fronts_report` (the trade-off fronts), :mod:`~udesmc.chatter.sweeps`
(option knobs in lockstep), and :mod:`~udesmc.chatter.study` (the entry point ``run_chatter``).
"""

__all__: list[str] = []
