"""The learner: TRPO/TRHPO trust-region updates, trained in one process or as a service.

``python -m learner.local`` trains in one process (``local.py``, the
``Trainer`` of ``trainer.py``); ``python -m learner`` is the learner process
of the distributed service (``service.py``), which batches the actors'
chunks and broadcasts each new policy's weights. The update itself is in
``trhpo.py``, over ``advantages.py``, ``information.py`` and
``trust_region.py``; the policy network is ``nets.policy``.
"""
