"""MOKA-RT: MOKA (mark-based visual prompting for open-world manipulation) as an asynchronous
actor runtime over Zenoh."""

from moka_rt.perception.keypoints import propose_keypoints

__all__ = ["propose_keypoints"]
__version__ = "0.1.0"
