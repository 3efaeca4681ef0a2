"""The cell as a Gymnasium environment: importing this package registers `twin/PushGrasp-v0`.

    import gymnasium, twin.gym
    env = gymnasium.make("twin/PushGrasp-v0", scenario="static-hard", render_mode="rgb_array")

The environment is twin.gym.env.PushGraspEnv (CellEnv on a SimWorld, the same code `twin run` and
`twin train` drive); twin.gym.agent.PolicyAgent lets the twin's own policies act through it.
docs/gym.md shows the loop a third-party agent uses.
"""

from __future__ import annotations

import gymnasium

ENV_ID = "twin/PushGrasp-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="twin.gym.env:PushGraspEnv", nondeterministic=False)

__all__ = ["ENV_ID"]
