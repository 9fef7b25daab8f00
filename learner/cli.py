"""The training flags both trainers take, generated from the config dataclasses.

``python -m learner.local`` and ``python -m learner`` build their parsers
with :func:`add_train_arguments`: the world's flags from
``actors.fourrooms.WorldConfig``, the training flags from :class:`TrainConfig`
and the stop rule's from :class:`Target` (``--target-*``). So every setting
has one flag, one default (the field's) and one check (the dataclass'
``__post_init__``).
"""

from __future__ import annotations

import argparse

from actors.fourrooms import WorldConfig
from plumbing.flags import add_config_arguments, config_of

from .config import TrainConfig
from .stopping import Target

WORLD = tuple(WorldConfig.__dataclass_fields__)
# what only the in-process trainer reads: the service's envs are its actors'
IN_PROCESS = ("num_envs", "actors")


def add_train_arguments(p: argparse.ArgumentParser, *, defaults: dict | None = None, skip: tuple = ()) -> None:
    """The world, training and stop-rule flags; ``defaults``: this program's own defaults for some;
    ``skip``: training settings it has no use for (they keep their defaults)."""
    add_config_arguments(p, WorldConfig, "the world (shared by every process of a run)")
    add_config_arguments(p, TrainConfig, "training (learner.config.TrainConfig)", skip=WORLD + tuple(skip),
                         defaults=defaults)
    add_config_arguments(p, Target, "stop rule (both bounds, over consecutive evaluations)", prefix="target_")


def config_from(args: argparse.Namespace, **overrides) -> TrainConfig:
    """The TrainConfig the parsed flags give; ValueError naming any bad setting."""
    config_of(WorldConfig, args)  # the world's own checks first, with their messages
    return config_of(TrainConfig, args, **overrides)


def target_from(args: argparse.Namespace) -> Target:
    return config_of(Target, args, prefix="target_")
