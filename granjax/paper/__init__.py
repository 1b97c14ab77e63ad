"""The reproduction of Shinde, Das & Rajesh, Phys. Rev. E 79, 021303 (2009),
built on the library :mod:`granjax`, which imports nothing from here.

- :mod:`.study`: the paper's models, ensembles run as resumable pieces, the
  comparison runs of its Sec. IV, and the labels and curves of its figures;
- :mod:`.experiments`: the registry and runner of the scripts in
  ``experiments/`` (``granjax run NAME``);
- :mod:`.analysis`: the estimators behind each claim (power-law fits over
  windows, crossover times, cusp exponents) with their systematic spreads;
- :mod:`.reproduction`: the claims against the published datasets, the page
  ``docs/reproduction.md``;
- :mod:`.docs`: the generated documentation pages and figure thumbnails
  (``python -m granjax.paper.docs``);
- :mod:`.commands`: the ``granjax run`` and ``granjax demo`` subcommands.
"""
