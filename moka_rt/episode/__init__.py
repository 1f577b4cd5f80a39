"""The MOKA episode's pure steps: lifting a reply to 3D, judging it against the simulator's
ground truth, and the episode's record and report."""
