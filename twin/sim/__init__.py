"""The MuJoCo twin of the cell: world (scene, objects), rendering, the simulated camera and arm.

Importing this package picks EGL for MuJoCo's offscreen rendering unless MUJOCO_GL is already set
(it must be set before mujoco is first imported); twin.sim.render falls back to ray casting when
no OpenGL backend works.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
