"""The torch code that more than one process builds or runs.

- :mod:`nets.policy`: the hierarchical policy (gate, options, values) of a
  ``hierarchical`` spec, which the learner trains and the actors act with;
- :mod:`nets.spectral`: the spectral network and its Cholesky layer of a
  ``spectral`` spec, which the spectral worker trains (and the learner will
  read eigenfunctions from), and the quotient it is trained on;
- :mod:`nets.keypoints`: the keypoints encoder both networks can put in front;
- :mod:`nets.linalg`: conjugate gradient, for the learner's trust-region step
  and the spectral worker's thesis step.

Imports: ``protocol`` only (the specs and weights that travel on the wire).
The actors, the learner and the spectral worker import this package; it
imports none of them.
"""
