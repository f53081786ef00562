"""``mavguide experiment``: the paper's Section 5 Monte Carlo (Figs. 2-12, Tables 2-4).

Modules, each importing only those above it:

- :mod:`~mavguide.experiment.settings`: :class:`Settings`, the presets, the solvers compared;
- :mod:`~mavguide.experiment.cases`: the random cases and the tasks that solve them;
- :mod:`~mavguide.experiment.tables`: the CSV tables of the output folder and the resume;
- :mod:`~mavguide.experiment.pool`: the tasks on the Dask executor (:mod:`mavguide.executor`);
- :mod:`~mavguide.experiment.report`, :mod:`~mavguide.experiment.plots`: ``report.md``, the PNGs;
- :mod:`~mavguide.experiment.run`: :func:`run_experiment`, all of it in one call.

The command line is :mod:`mavguide.cli.experiment`.
"""

#: The modules (import them: this package imports none of them).
__all__ = ["cases", "plots", "pool", "report", "run", "settings", "tables"]
