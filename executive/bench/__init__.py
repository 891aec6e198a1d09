"""``executive bench``: the paper's evaluation on recorded data and in the simulator.

Recorded data (``executive bench construction|substitution|arbitration``):

- :mod:`executive.bench.recorded`: the dataset format (objects/, scio.csv,
  objects.json, sets.json; or the labelled substitution objects), validated;
- :mod:`executive.bench.metrics`: rank metrics (average rank, rank %, hits@k,
  completion, % correct);
- :mod:`executive.bench.construction`, :mod:`executive.bench.substitution`,
  :mod:`executive.bench.arbitration`: one benchmark each: rank a set, the truth's rank
  under every ablation or strategy, the summary;
- :mod:`executive.bench.holdout`: material scores from models that never saw the
  object (leave one object out);
- :mod:`executive.bench.parallel`: sets over all cores, progress bar, resumable
  checkpoint;
- :mod:`executive.bench.report`: tables beside the paper's figures, JSON documents;
- :mod:`executive.bench.plots`: the PNG plot of a summary.

Simulator (``executive bench sim``): :mod:`executive.bench.sim` and
:mod:`executive.datagen.sim_trials`.
"""
