"""What every process needs around its algorithm, and the processes that only serve the others.

- :mod:`plumbing.runtime`: structured log lines, the stop signal, the flags
  every process takes (and their ``EIGENHRL_<FLAG>`` environment defaults),
  torch thread counts, a service's life as an exit code, a free port;
- :mod:`plumbing.responder`: queryables served from their own thread, and the
  hand-offs between Zenoh callbacks and a main loop;
- :mod:`plumbing.telemetry`: live logs to Rerun;
- :mod:`plumbing.checkpoint`: atomic checkpoint files;
- :mod:`plumbing.router`: the embedded Zenoh router (``python -m plumbing.router``);
- :mod:`plumbing.probe`: the readiness probe (``python -m plumbing.probe NAME``).

Imports: ``protocol`` only. Actors, learner, spectral worker and the deploy
runner import this package; it imports none of them.
"""
