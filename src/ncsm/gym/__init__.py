"""ncsm as a Gymnasium environment (docs/gym.md): ``CameraSpaceReachEnv``, its expert ``CSMPolicy``.

Importing this module registers ``ncsm/CameraSpaceReach-v0``::

    import gymnasium
    import ncsm.gym

    env = gymnasium.make("ncsm/CameraSpaceReach-v0", scenario="scenarios/sweep_default.toml")
    observation, info = env.reset(seed=3)      # trial 3 of that sweep

(``gymnasium.make("ncsm.gym:ncsm/CameraSpaceReach-v0", ...)`` imports it on the way.) Needs the ``gym``
extra: ``pip install 'ncsm[gym]'``.
"""

import gymnasium

from ncsm.gym.env import ENV_ID, CameraSpaceReachEnv, CommandSource, make_env
from ncsm.gym.policy import CSMPolicy

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="ncsm.gym.env:make_env")

__all__ = ["ENV_ID", "CSMPolicy", "CameraSpaceReachEnv", "CommandSource", "make_env"]
