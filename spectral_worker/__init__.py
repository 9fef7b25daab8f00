"""The spectral worker: learns Laplacian eigenfunctions from the state-graph stream.

``python -m spectral_worker`` (``service.py``) keeps the actors' edges in a
bounded graph store (``graph_store.py``), trains the spectral network of
``nets.spectral`` on it (``train.py``: the thesis' update in
``thesis_step.py``, the baselines in ``baselines.py``), scores it against the
room's exact eigenvectors (``spectrum.py``, ``exact_eval.py``) and publishes
its weights. ``heatmaps.py`` and ``cluster.py`` are offline checks, and ``pvf.py``
runs LSPI on the room's exact, learned and kernel bases (proto-value functions).
"""
