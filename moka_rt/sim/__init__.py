"""The simulated world: a Franka Panda on a table with cameras and the evaluation tasks.

Importing this package selects the headless OpenGL backend (:mod:`moka_rt.sim.gl`) before
mujoco is imported anywhere.
"""

from moka_rt.sim import gl as gl
