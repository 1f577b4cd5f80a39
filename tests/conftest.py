"""Test session setup: headless MuJoCo rendering before anything imports mujoco."""

import moka_rt.sim  # noqa: F401  (sets MUJOCO_GL=egl unless the user chose another backend)
