"""``moka-rt eval``: MOKA episodes in parallel lockstep worker runtimes, and their tables."""
