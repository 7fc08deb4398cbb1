"""Actors: the pymunk world, the episode kernel and its gymnasium env, the PID guide, rollouts and the transition sink.

Importing this package registers ``scenaug/Nav-v0`` with gymnasium and
nothing heavier (no torch), so ``gymnasium.make("scenaug/Nav-v0", ...)`` is
cheap; ``gymnasium.make("scenaug.actors:scenaug/Nav-v0", ...)`` imports it for you.
"""

from __future__ import annotations

import gymnasium

ENV_ID = "scenaug/Nav-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="scenaug.actors.world.env:NavEnv")
