"""The distilled student policy (PyTorch, CPU): images, proprioception and the instruction in,
the 7-D end-effector twist and gripper action out. Needs the ``policy`` extra (torch) and, to
train from a dataset, the ``dataset`` extra. Import the submodules: ``model``, ``data``,
``train``, ``checkpoint``, ``inference``, ``cli``."""

from moka_rt.policy.errors import CheckpointError, PolicyError, PolicyInputError
from moka_rt.policy.text import encode_instruction

__all__ = ["CheckpointError", "PolicyError", "PolicyInputError", "encode_instruction"]
