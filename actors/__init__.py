"""Rollout actors and the four-room environment they step.

Importing this package registers ``eigenhrl/FourRooms-v0`` with gymnasium (with
a vector entry point for the batched env), so both
``gymnasium.make("eigenhrl/FourRooms-v0")`` after ``import actors`` and
``gymnasium.make("actors:eigenhrl/FourRooms-v0")`` work. It stays light: numpy,
scipy and gymnasium only, no torch or zenoh.
"""

import gymnasium

ENV_ID = "eigenhrl/FourRooms-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID,
        entry_point="actors.fourrooms.env:FourRoomsEnv",
        vector_entry_point="actors.fourrooms.vector:FourRoomsVectorEnv",
    )

__all__ = ["ENV_ID"]
